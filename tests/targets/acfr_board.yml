# The acfr/cam_lidar_calibration board of ../shared/data/acfr-vlp16 (its params.yaml): a 610 x 850 mm backing
# board carrying a checkerboard of 7 x 5 inner corners with 95 mm squares, centred on the board.
# The board is portrait (see images/pose1.png): 5 inner corners across its 610 mm width (6 squares, 570 mm)
# and 7 down its 850 mm height (8 squares, 760 mm); the other way round, 8 squares would not fit across 610 mm.
type: plate
plate_size_m: [0.61, 0.85]
pattern: {kind: checkerboard, inner_corners: [5, 7], square_m: 0.095, origin_m: [0.115, 0.14]}
