// thermomap verify report: a small 2D-canvas point viewer (drag to rotate, wheel to zoom) and,
// when served by `thermomap verify --serve`, accept/reject buttons that POST to /decision.
// Testing hook: a URL fragment `#autoreject=<pair_id>` clicks that pair's "reject" button on load.
(function () {
  "use strict";
  var COLORS = ["#ff5a36", "#36c3ff", "#7dff5a", "#ffd836", "#d65aff", "#ffffff"];
  var data = JSON.parse(document.getElementById("verify-data").textContent);

  function Viewer(canvas, cloud) {
    var ratio = window.devicePixelRatio || 1;
    canvas.width = canvas.clientWidth * ratio || 400;
    canvas.height = canvas.clientHeight * ratio || 320;
    var ctx = canvas.getContext("2d");
    var yaw = 0.6, pitch = 0.4, zoom = 1.0, dragging = null;
    var pts = cloud.points, planes = cloud.plane;
    var radius = cloud.radius_m > 0 ? cloud.radius_m : 1.0;
    function draw() {
      var w = canvas.width, h = canvas.height, s = zoom * 0.45 * Math.min(w, h) / radius;
      ctx.fillStyle = "#111";
      ctx.fillRect(0, 0, w, h);
      var cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
      var order = [], proj = [];
      for (var i = 0; i < pts.length; i++) {
        // LiDAR x forward, y left, z up: look along -x, screen right = -y, up = z
        var x = pts[i][0], y = pts[i][1], z = pts[i][2];
        var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
        var depth = cp * x1 + sp * z, up = -sp * x1 + cp * z;
        proj.push([w / 2 - s * y1, h / 2 - s * up, depth]);
        order.push(i);
      }
      order.sort(function (a, b) { return proj[b][2] - proj[a][2]; });
      for (var k = 0; k < order.length; k++) {
        var p = proj[order[k]];
        ctx.fillStyle = COLORS[planes[order[k]] % COLORS.length];
        ctx.fillRect(p[0] - 1.5, p[1] - 1.5, 3, 3);
      }
    }
    canvas.addEventListener("mousedown", function (e) { dragging = [e.clientX, e.clientY]; });
    window.addEventListener("mouseup", function () { dragging = null; });
    window.addEventListener("mousemove", function (e) {
      if (!dragging) { return; }
      yaw += (e.clientX - dragging[0]) * 0.01;
      pitch = Math.max(-1.5, Math.min(1.5, pitch + (e.clientY - dragging[1]) * 0.01));
      dragging = [e.clientX, e.clientY];
      draw();
    });
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      zoom = Math.max(0.2, Math.min(20, zoom * (e.deltaY < 0 ? 1.1 : 1 / 1.1)));
      draw();
    }, { passive: false });
    draw();
  }

  function setState(pairId, text) {
    var el = document.getElementById("state-" + pairId);
    if (el) { el.textContent = text; }
    var log = document.getElementById("decision-log");
    if (log) { log.setAttribute("data-last", pairId + ":" + text); log.textContent = pairId + ": " + text; }
  }

  function decide(pairId, decision) {
    var noteEl = document.getElementById("note-" + pairId);
    var body = JSON.stringify({ pair_id: pairId, decision: decision, note: noteEl ? noteEl.value : "" });
    setState(pairId, "sending " + decision + "...");
    var headers = { "Content-Type": "application/json", "X-Thermomap-Token": data.token };
    return fetch("/decision", { method: "POST", headers: headers, body: body })
      .then(function (r) { return r.json().then(function (j) { return [r.ok, j]; }); })
      .then(function (res) {
        if (res[0]) {
          setState(pairId, "recorded: " + res[1].status);
          showStatus(pairId, res[1].status);
        } else {
          setState(pairId, "error: " + (res[1].error || "?"));
        }
      })
      .catch(function (err) { setState(pairId, "error: " + err); });
  }

  data.pairs.forEach(function (pair) {
    var canvas = document.getElementById("cloud-" + pair.pair_id);
    if (canvas && pair.cloud) { new Viewer(canvas, pair.cloud); }
  });

  function showStatus(pairId, status) {
    var box = document.getElementById("pair-" + pairId);
    if (box) {
      box.classList.toggle("rejected", status === "rejected");
      var span = box.querySelector(".status");
      if (span) { span.textContent = status; }
    }
    document.querySelectorAll("td[data-status-of]").forEach(function (td) {
      if (td.getAttribute("data-status-of") === pairId) { td.textContent = status; }
    });
  }

  if (data.serve) {
    // The page was built when the server started; the statuses as in dataset.yml now:
    fetch("/status?token=" + encodeURIComponent(data.token))
      .then(function (r) { return r.json(); })
      .then(function (j) { Object.keys(j.statuses || {}).forEach(function (p) { showStatus(p, j.statuses[p]); }); })
      .catch(function () {});
    document.querySelectorAll("button[data-decision]").forEach(function (b) {
      b.addEventListener("click", function () { decide(b.getAttribute("data-pair"), b.getAttribute("data-decision")); });
    });
    var m = /#autoreject=([^&]+)/.exec(window.location.hash);
    if (m) {
      var target = document.querySelector('button[data-decision="reject"][data-pair="' + decodeURIComponent(m[1]) + '"]');
      if (target) { target.click(); } else { setState(decodeURIComponent(m[1]), "error: no such pair"); }
    }
  } else {
    document.querySelectorAll(".review").forEach(function (el) { el.style.display = "none"; });
  }
})();
