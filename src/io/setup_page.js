// The check page of `ejecta setup --html` (src/io/setup.cpp embeds this file in the library at build
// time, CMakeLists.txt): the frames setup examined, with what it found drawn over them; the
// impact point (orthographic camera) and the lines can be dragged, and the shot.toml below
// follows every move, ready to copy or download. Everything it needs is in the page: the frames
// as PNG data URIs and the geometry as JSON in <script id="setup-data">; nothing is fetched.
//
// Opened with "#selftest" the page checks itself once the first frame is drawn: it drags the
// first line 10 px down with pointer events, then appends to the title
// "[check page: frame WxH drawn, P % lit, line moved D px, toml changed yes|no]" for a headless
// browser to read (tests/browser/setup_page.sh).
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("setup-data").textContent);
  var canvas = document.getElementById("frame");
  var ctx = canvas.getContext("2d");
  var slider = document.getElementById("slider");
  var label = document.getElementById("frame-label");
  var text = document.getElementById("toml");
  var zoom = Math.max(1, Math.floor(900 / data.width));
  canvas.width = data.width * zoom;
  canvas.height = data.height * zoom;
  slider.max = String(data.frames.length - 1);
  slider.value = String(Math.floor((data.frames.length - 1) / 2));

  var state = {
    impact: data.impact.slice(),
    lines: data.lines.map(function (l) {
      return { name: l.name, from: l.from.slice(), to: l.to.slice() };
    })
  };
  var images = data.frames.map(function (f) {
    var im = new Image();
    im.onload = function () {
      if (Number(slider.value) === data.frames.indexOf(f)) draw();
    };
    im.src = f.png;
    return im;
  });

  function fmt(v) {
    return String(Math.round(v * 1000) / 1000);
  }
  function px(v) {
    return (v + 0.5) * zoom;  // image coordinates (pixel centres) to canvas pixels
  }

  function draw() {
    var k = Number(slider.value), f = data.frames[k], im = images[k];
    ctx.imageSmoothingEnabled = false;
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (im.complete && im.naturalWidth > 0) ctx.drawImage(im, 0, 0, canvas.width, canvas.height);
    label.textContent = "frame " + f.index + (f.edges ? "" : " (" + f.problem + ")");
    ctx.lineWidth = 1;
    if (f.edges) {
      var e = f.edges;
      ctx.strokeStyle = "#2c2";
      ctx.beginPath();
      ctx.moveTo(px(e.l0 + e.l1 * e.top), px(e.top));
      ctx.lineTo(px(e.l0 + e.l1 * e.bottom), px(e.bottom));
      ctx.moveTo(px(e.r0 + e.r1 * e.top), px(e.top));
      ctx.lineTo(px(e.r0 + e.r1 * e.bottom), px(e.bottom));
      ctx.stroke();
    }
    ctx.strokeStyle = "#39f";
    ctx.beginPath();
    ctx.moveTo(0, px(data.surface_row));
    ctx.lineTo(canvas.width, px(data.surface_row));
    ctx.stroke();
    ctx.strokeStyle = "#fd0";
    ctx.lineWidth = 2;
    state.lines.forEach(function (l) {
      ctx.beginPath();
      ctx.moveTo(px(l.from[0]), px(l.from[1]));
      ctx.lineTo(px(l.to[0]), px(l.to[1]));
      ctx.stroke();
    });
    ctx.strokeStyle = "#f33";
    var x = px(state.impact[0]), y = px(state.impact[1]);
    ctx.beginPath();
    ctx.moveTo(x - 8, y);
    ctx.lineTo(x + 8, y);
    ctx.moveTo(x, y - 8);
    ctx.lineTo(x, y + 8);
    ctx.stroke();
  }

  // The shot.toml with the dragged values: impact_px, and each line's from_px / to_px in the
  // [[lines]] block that carries its name.
  function toml() {
    var t = data.toml;
    if (data.projection === "orthographic")
      t = t.replace(/^impact_px = \[.*\]$/m,
                    "impact_px = [" + fmt(state.impact[0]) + ", " + fmt(state.impact[1]) + "]");
    var blocks = t.split("\n[[lines]]\n");
    for (var b = 1; b < blocks.length; ++b) {
      state.lines.forEach(function (l) {
        if (blocks[b].indexOf('name = "' + l.name + '"') !== 0) return;
        blocks[b] = blocks[b]
            .replace(/^from_px = \[.*\]$/m,
                     "from_px = [" + fmt(l.from[0]) + ", " + fmt(l.from[1]) + "]")
            .replace(/^to_px = \[.*\]$/m, "to_px = [" + fmt(l.to[0]) + ", " + fmt(l.to[1]) + "]");
      });
    }
    return blocks.join("\n[[lines]]\n");
  }
  function update() {
    draw();
    text.value = toml();
  }

  function image_point(ev) {
    var r = canvas.getBoundingClientRect();
    return [(ev.clientX - r.left) * canvas.width / r.width / zoom - 0.5,
            (ev.clientY - r.top) * canvas.height / r.height / zoom - 0.5];
  }
  function distance_to_segment(p, a, b) {
    var dx = b[0] - a[0], dy = b[1] - a[1], len2 = dx * dx + dy * dy;
    var along = len2 > 0 ? ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2 : 0;
    var s = Math.max(0, Math.min(1, along));
    return Math.hypot(p[0] - a[0] - s * dx, p[1] - a[1] - s * dy);
  }
  var drag = null;
  canvas.addEventListener("pointerdown", function (ev) {
    var p = image_point(ev), reach = 6 / zoom + 1;
    if (data.projection === "orthographic" &&
        Math.hypot(p[0] - state.impact[0], p[1] - state.impact[1]) <= reach) {
      drag = { what: "impact", last: p };
    } else {
      state.lines.forEach(function (l, i) {
        if (!drag && distance_to_segment(p, l.from, l.to) <= reach) drag = { what: i, last: p };
      });
    }
    if (drag && canvas.setPointerCapture && ev.pointerId !== undefined) {
      try { canvas.setPointerCapture(ev.pointerId); } catch (e) { /* synthetic events */ }
    }
  });
  canvas.addEventListener("pointermove", function (ev) {
    if (!drag) return;
    var p = image_point(ev), dx = p[0] - drag.last[0], dy = p[1] - drag.last[1];
    drag.last = p;
    if (drag.what === "impact") {
      state.impact[0] += dx;
      state.impact[1] += dy;
    } else {
      var l = state.lines[drag.what];
      l.from[0] += dx; l.from[1] += dy;
      l.to[0] += dx; l.to[1] += dy;
    }
    update();
  });
  canvas.addEventListener("pointerup", function () { drag = null; });
  slider.addEventListener("input", draw);

  document.getElementById("copy").addEventListener("click", function () {
    text.select();
    if (navigator.clipboard) navigator.clipboard.writeText(text.value);
    else document.execCommand("copy");
  });
  document.getElementById("download").addEventListener("click", function () {
    var a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([text.value], { type: "text/plain" }));
    a.download = "shot.toml";
    document.body.appendChild(a);
    a.click();
    a.remove();
  });
  text.value = toml();

  function self_test() {
    var k = Number(slider.value), drawn = images[k].naturalWidth + "x" + images[k].naturalHeight;
    // What the canvas shows: the share of its pixels brighter than near-black.
    var pixels = ctx.getImageData(0, 0, canvas.width, canvas.height).data, lit = 0;
    for (var q = 0; q < pixels.length; q += 4) if (pixels[q + 1] > 16) ++lit;
    var lit_percent = Math.round(400 * lit / pixels.length);
    var before = text.value, l = state.lines[0], y0 = l.from[1];
    var r = canvas.getBoundingClientRect();
    var mid = [(l.from[0] + l.to[0]) / 2, (l.from[1] + l.to[1]) / 2];
    function at(p) {
      return { clientX: r.left + (p[0] + 0.5) * zoom * r.width / canvas.width,
               clientY: r.top + (p[1] + 0.5) * zoom * r.height / canvas.height,
               bubbles: true, pointerId: 1 };
    }
    canvas.dispatchEvent(new PointerEvent("pointerdown", at(mid)));
    canvas.dispatchEvent(new PointerEvent("pointermove", at([mid[0], mid[1] + 5])));
    canvas.dispatchEvent(new PointerEvent("pointermove", at([mid[0], mid[1] + 10])));
    canvas.dispatchEvent(new PointerEvent("pointerup", at([mid[0], mid[1] + 10])));
    document.title += " [check page: frame " + drawn + " drawn, " + lit_percent +
                      " % lit, line moved " +
                      fmt(l.from[1] - y0) + " px, toml changed " +
                      (text.value !== before ? "yes" : "no") + "]";
  }
  var first = images[Number(slider.value)];
  function ready() {
    draw();
    if (location.hash === "#selftest") self_test();
  }
  if (first.complete && first.naturalWidth > 0) ready();
  else first.addEventListener("load", ready);
})();
