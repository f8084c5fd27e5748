// The report's 3D view: an orthographic projection on a 2D canvas, rotated by dragging.
// Plain JavaScript, no library (the page must work offline and stand alone).
// Data: the JSON island #scene-data written by mc_pin.page.render (world frame, metres).
(function () {
  "use strict";
  var island = document.getElementById("scene-data");
  var canvas = document.getElementById("view3d");
  if (!island || !canvas) { return; }
  var scene = JSON.parse(island.textContent);
  if (!scene) { return; }
  var ctx = canvas.getContext("2d");
  var tip = document.getElementById("view-tip");
  var poseSelect = document.getElementById("view-pose");
  var magnifySelect = document.getElementById("view-magnify");
  var nominalBox = document.getElementById("view-nominal");
  var C = scene.colours;
  var state = { yaw: -0.9, pitch: 0.45, zoom: 1.0, pose: 0, magnify: scene.magnify, nominal: false };
  var projected = [];

  scene.poses.forEach(function (p, k) {
    var option = document.createElement("option");
    option.value = k;
    option.textContent = p.pose + " (" + p.why + ")";
    poseSelect.appendChild(option);
  });
  [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000, 100000].forEach(function (m) {
    var option = document.createElement("option");
    option.value = m;
    option.textContent = String(m);
    if (m === scene.magnify) { option.selected = true; }
    magnifySelect.appendChild(option);
  });
  if (!Array.prototype.some.call(magnifySelect.options, function (o) { return Number(o.value) === scene.magnify; })) {
    var extra = document.createElement("option");
    extra.value = scene.magnify; extra.textContent = String(scene.magnify); extra.selected = true;
    magnifySelect.appendChild(extra);
  }

  // Centre and size of everything drawn (measured points and the calibrated skeletons).
  var all = scene.measured.filter(Boolean).slice();
  scene.poses.forEach(function (p) { all = all.concat(p.after.joints, [p.after.tool]); });
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  all.forEach(function (v) { for (var i = 0; i < 3; i++) { lo[i] = Math.min(lo[i], v[i]); hi[i] = Math.max(hi[i], v[i]); } });
  var centre = [0, 1, 2].map(function (i) { return 0.5 * (lo[i] + hi[i]); });
  // The bounding box's diagonal: whatever the rotation, the scene stays in the canvas.
  var size = Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1.0;

  function resize() {
    var ratio = window.devicePixelRatio || 1;
    var width = canvas.clientWidth || 960, height = canvas.clientHeight || 560;
    canvas.width = Math.round(width * ratio);
    canvas.height = Math.round(height * ratio);
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    draw();
  }

  // World (z up) to screen: yaw about z, then pitch about the screen's horizontal axis.
  function project(v) {
    var x = v[0] - centre[0], y = v[1] - centre[1], z = v[2] - centre[2];
    var cy = Math.cos(state.yaw), sy = Math.sin(state.yaw), cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    var xr = cy * x - sy * y, yr = sy * x + cy * y;
    var depth = cp * yr + sp * z, up = -sp * yr + cp * z;
    var width = canvas.clientWidth || 960, height = canvas.clientHeight || 560;
    var scale = 0.95 * Math.min(width, height) / size * state.zoom;
    return [width / 2 + scale * xr, height / 2 - scale * up, depth];
  }

  function line(a, b, colour, width, dash) {
    var p = project(a), q = project(b);
    ctx.beginPath();
    ctx.setLineDash(dash || []);
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.moveTo(p[0], p[1]);
    ctx.lineTo(q[0], q[1]);
    ctx.stroke();
    ctx.setLineDash([]);
  }

  function dot(v, colour, radius, outline) {
    var p = project(v);
    ctx.beginPath();
    ctx.fillStyle = outline ? "#ffffff" : colour;
    ctx.arc(p[0], p[1], radius, 0, 2 * Math.PI);
    ctx.fill();
    if (outline) { ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.stroke(); }
    return p;
  }

  function skeleton(points, colour, width, alpha) {
    ctx.globalAlpha = alpha;
    scene.parents.forEach(function (parent, j) {
      if (parent >= 0) { line(points.joints[parent], points.joints[j], colour, width); }
    });
    line(points.joints[scene.tool_joint], points.tool, colour, width);
    points.closures.forEach(function (pair, c) {
      var closure = scene.closures[c];
      line(points.joints[closure.joint1], pair[0], colour, width);
      line(points.joints[closure.joint2], pair[1], C.closure, width, [4, 3]);
      line(pair[0], pair[1], C.closure, width + 1, [2, 2]);
    });
    points.joints.forEach(function (v, j) { if (j > 0) { dot(v, colour, 3.5, true); } });
    dot(points.tool, colour, 4.5, true);
    ctx.globalAlpha = 1;
  }

  // A faint grid on the floor of the bounding box: depth and orientation at a glance.
  function floor() {
    var raw = size / 8, decade = Math.pow(10, Math.floor(Math.log10(raw)));
    var step = decade * (raw / decade >= 5 ? 5 : raw / decade >= 2 ? 2 : 1);
    var x0 = Math.floor(lo[0] / step) * step, x1 = Math.ceil(hi[0] / step) * step;
    var y0 = Math.floor(lo[1] / step) * step, y1 = Math.ceil(hi[1] / step) * step;
    for (var x = x0; x <= x1 + 1e-9; x += step) { line([x, y0, lo[2]], [x, y1, lo[2]], "#e3e6ea", 1); }
    for (var y = y0; y <= y1 + 1e-9; y += step) { line([x0, y, lo[2]], [x1, y, lo[2]], "#e3e6ea", 1); }
    return step;
  }

  function axes() {
    var length = 0.15 * size, origin = [lo[0], lo[1], lo[2]];
    ["x", "y", "z"].forEach(function (label, i) {
      var end = origin.slice(); end[i] += length;
      line(origin, end, "#999999", 1.5);
      var p = project(end);
      ctx.fillStyle = "#777777";
      ctx.font = "12px sans-serif";
      ctx.fillText(label, p[0] + 3, p[1] - 3);
    });
  }

  function vector(from, to, colour) {
    if (!from || !to) { return; }
    var end = [0, 1, 2].map(function (i) { return from[i] + state.magnify * (to[i] - from[i]); });
    line(from, end, colour, 1.5);
    dot(end, colour, 2.5);
  }

  function draw() {
    var width = canvas.clientWidth || 960, height = canvas.clientHeight || 560;
    ctx.clearRect(0, 0, width, height);
    var step = floor();
    axes();
    var pose = scene.poses[state.pose];
    if (state.nominal) { skeleton(pose.before, C.before, 1.5, 0.85); }
    skeleton(pose.after, C.skeleton, 2.5, 1.0);
    projected = [];
    scene.measured.forEach(function (m, k) {
      if (!m) { return; }
      if (state.nominal && scene.before[k]) {
        // The nominal model's prediction where it really is (not magnified).
        line(m, scene.before[k], C.before, 1, [3, 3]);
        dot(scene.before[k], C.before, 2.5);
      }
      vector(m, scene.after[k], scene.outlier[k] ? C.outlier : C.after);
      var p = dot(m, C.measured, 3.5);
      if (k === pose.index) { ctx.beginPath(); ctx.strokeStyle = C.measured; ctx.lineWidth = 1.5; ctx.arc(p[0], p[1], 8, 0, 2 * Math.PI); ctx.stroke(); }
      projected.push([p[0], p[1], k]);
    });
    ctx.fillStyle = "#555555";
    ctx.font = "12px sans-serif";
    ctx.fillText("calibrated error vectors × " + state.magnify + ";  floor grid " + (1000 * step) + " mm", 10, height - 10);
  }

  var drag = null;
  canvas.addEventListener("pointerdown", function (event) {
    drag = [event.clientX, event.clientY];
    canvas.setPointerCapture(event.pointerId);
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  canvas.addEventListener("pointermove", function (event) {
    if (drag) {
      state.yaw += 0.01 * (event.clientX - drag[0]);
      state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + 0.01 * (event.clientY - drag[1])));
      drag = [event.clientX, event.clientY];
      draw();
      return;
    }
    var box = canvas.getBoundingClientRect(), x = event.clientX - box.left, y = event.clientY - box.top;
    var best = null, bestDistance = 64;
    projected.forEach(function (p) {
      var d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
      if (d < bestDistance) { best = p; bestDistance = d; }
    });
    if (!best) { tip.hidden = true; return; }
    var k = best[2], m = scene.measured[k], a = scene.after[k], b = scene.before[k];
    function mm(p) { return p ? (1000 * Math.hypot(p[0] - m[0], p[1] - m[1], p[2] - m[2])).toPrecision(3) + " mm" : "n/a"; }
    tip.textContent = "pose " + scene.ids[k] + ": error " + mm(b) + " before, " + mm(a) + " after" + (scene.outlier[k] ? " (outlier)" : "");
    tip.style.left = (x + 12) + "px";
    tip.style.top = (y + 12) + "px";
    tip.hidden = false;
  });
  canvas.addEventListener("wheel", function (event) {
    event.preventDefault();
    state.zoom *= Math.exp(-0.001 * event.deltaY);
    draw();
  }, { passive: false });
  poseSelect.addEventListener("change", function () { state.pose = Number(poseSelect.value); draw(); });
  magnifySelect.addEventListener("change", function () { state.magnify = Number(magnifySelect.value); draw(); });
  nominalBox.addEventListener("change", function () { state.nominal = nominalBox.checked; draw(); });
  document.getElementById("view-reset").addEventListener("click", function () {
    state.yaw = -0.9; state.pitch = 0.45; state.zoom = 1.0; draw();
  });
  canvas.addEventListener("keydown", function (event) {
    var turns = { ArrowLeft: [-0.1, 0], ArrowRight: [0.1, 0], ArrowUp: [0, -0.1], ArrowDown: [0, 0.1] }[event.key];
    if (turns) {
      state.yaw += turns[0];
      state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + turns[1]));
    } else if (event.key === "+" || event.key === "=") {
      state.zoom *= 1.15;
    } else if (event.key === "-") {
      state.zoom /= 1.15;
    } else {
      return;
    }
    event.preventDefault();
    draw();
  });
  window.addEventListener("resize", resize);
  resize();
  canvas.setAttribute("data-drawn", "true");
})();
