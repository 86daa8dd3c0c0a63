"""The seed's Appendix A example files (thermal_intrinsics.yml, calibration_file.yml), verbatim."""

SEED_INTRINSICS = """\
%YAML:1.0
calibrationDate: "Mon Jun 13 15:12:33 2016\\n"
cameraMatrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 7.9779318641666737e+02, 0., 3.9059562691094516e+02,
           0., 7.9779318641666737e+02, 2.8346012164769610e+02,
           0., 0., 1. ]
distCoeffs: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -1.1367139173063034e-01, -6.8754577114807203e-01,
            9.9828733379039186e-04, 6.7004617733327334e-03,
            1.8637294421462314e+00 ]
"""

SEED_EXTRINSICS = """\
extrinsicRotTrans: !!opencv-matrix
   rows: 3
   cols: 4
   dt: f
   data: [ -2.02291012e-02, -1.30996799e+00, -3.50462832e-03,
            8.42574081e+01, -4.25581560e-02, 5.14101516e-03,
           -9.01831210e-01, -6.02842426e+00, 9.46532905e-01,
           -3.29444781e-02, -4.46327366e-02, 1.28000809e+02 ]
"""

SEED_CALIBRATION = SEED_INTRINSICS.replace("15:12:33", "17:40:09") + SEED_EXTRINSICS
