// The task page: box re-selection (click a candidate, or drag to draw), the text kept in localStorage until the
// server has confirmed it, an idempotent submit (one client-made key per task, sent again on every retry).
(function () {
  "use strict";
  var form = document.getElementById("task-form");
  if (!form) return;
  var taskId = form.dataset.taskId;
  var csrf = form.dataset.csrf;
  var storeKey = "ltrrie:task:" + taskId;
  var textarea = document.getElementById("instruction");
  var statusEl = document.getElementById("status");
  var button = document.getElementById("submit");
  var t0 = Date.now();

  function newKey() {
    if (window.crypto && crypto.randomUUID) return crypto.randomUUID();
    var a = new Uint8Array(16);
    crypto.getRandomValues(a);
    return Array.prototype.map.call(a, function (b) { return ("0" + b.toString(16)).slice(-2); }).join("");
  }
  function load() {
    try { return JSON.parse(localStorage.getItem(storeKey)); } catch (e) { return null; }
  }
  function save() {
    try { localStorage.setItem(storeKey, JSON.stringify(state)); } catch (e) { /* private mode: keep in memory */ }
  }
  function forget() {
    try { localStorage.removeItem(storeKey); } catch (e) { /* ignore */ }
  }
  function show(msg, isError) {
    statusEl.textContent = msg;
    statusEl.classList.toggle("error", !!isError);
  }
  function sleep(ms) { return new Promise(function (r) { setTimeout(r, ms); }); }

  var state = load();
  if (!state || typeof state.key !== "string") state = { key: newKey(), text: "", target: null, receptacle: null };
  form.elements.submission_key.value = state.key;

  // ---- boxes ---------------------------------------------------------------------------------------------
  Array.prototype.forEach.call(form.querySelectorAll("figure.side"), function (fig) {
    var name = fig.dataset.side;
    var svg = fig.querySelector("svg");
    var chosen = svg.querySelector(".chosen");
    var drawing = svg.querySelector(".drawing");
    var cands = Array.prototype.slice.call(svg.querySelectorAll(".cand"));
    var W = Number(fig.dataset.width), H = Number(fig.dataset.height);
    var original = fig.dataset.bbox.split(",").map(Number);
    var label = fig.querySelector(".choice");
    var reset = fig.querySelector(".reset");
    var originalLabel = label.textContent;

    function bboxOf(el) { return el.dataset.bbox.split(",").map(Number); }
    function setRect(r, b) {
      r.setAttribute("x", b[0]); r.setAttribute("y", b[1]);
      r.setAttribute("width", Math.max(0, b[2] - b[0])); r.setAttribute("height", Math.max(0, b[3] - b[1]));
    }
    function candidate(i) { return cands.filter(function (c) { return Number(c.dataset.index) === i; })[0]; }
    function apply(choice) {
      if (choice && choice.candidate != null && !candidate(choice.candidate)) choice = null;
      state[name] = choice;
      cands.forEach(function (c) {
        c.classList.toggle("selected", !!choice && choice.candidate === Number(c.dataset.index));
      });
      if (!choice) {
        setRect(chosen, original); label.textContent = originalLabel;
      } else if (choice.candidate != null) {
        var c = candidate(choice.candidate);
        setRect(chosen, bboxOf(c)); label.textContent = (c.dataset.class || "box") + " (your choice)";
      } else {
        setRect(chosen, choice.bbox); label.textContent = "your own box";
      }
      reset.hidden = !choice;
      fig.classList.toggle("reselected", !!choice);
      form.elements[name + "_candidate"].value = choice && choice.candidate != null ? choice.candidate : "";
      form.elements[name + "_bbox"].value = choice && choice.bbox ? choice.bbox.join(",") : "";
      save();
    }
    function toImage(e) {
      var pt = svg.createSVGPoint();
      pt.x = e.clientX; pt.y = e.clientY;
      var p = pt.matrixTransform(svg.getScreenCTM().inverse());
      return [Math.min(W, Math.max(0, p.x)), Math.min(H, Math.max(0, p.y))];
    }
    function span(a, b) {
      return [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.max(a[0], b[0]), Math.max(a[1], b[1])];
    }
    var start = null, startClient = null, startCand = null, dragging = false;
    svg.addEventListener("pointerdown", function (e) {
      if (e.button !== 0) return;
      start = toImage(e); startClient = [e.clientX, e.clientY];
      startCand = e.target.closest ? e.target.closest(".cand") : null;
      dragging = false;
      try { svg.setPointerCapture(e.pointerId); } catch (err) { /* old browsers */ }
      e.preventDefault();
    });
    svg.addEventListener("pointermove", function (e) {
      if (!start) return;
      if (!dragging && Math.hypot(e.clientX - startClient[0], e.clientY - startClient[1]) > 5) dragging = true;
      if (dragging) { setRect(drawing, span(start, toImage(e))); drawing.setAttribute("visibility", "visible"); }
    });
    function finish(e) {
      if (!start) return;
      drawing.setAttribute("visibility", "hidden");
      if (dragging) {
        var b = span(start, toImage(e)).map(function (v) { return Math.round(v * 10) / 10; });
        if (b[2] - b[0] >= 4 && b[3] - b[1] >= 4) apply({ bbox: b });
      } else if (startCand) {
        apply({ candidate: Number(startCand.dataset.index) });
      }
      start = null;
    }
    svg.addEventListener("pointerup", finish);
    svg.addEventListener("pointercancel", function () { start = null; drawing.setAttribute("visibility", "hidden"); });
    cands.forEach(function (c) {
      c.addEventListener("keydown", function (e) {
        if (e.key === "Enter" || e.key === " ") { e.preventDefault(); apply({ candidate: Number(c.dataset.index) }); }
      });
    });
    reset.addEventListener("click", function () { apply(null); });
    fig.addEventListener("keydown", function (e) {
      if (e.key === "Escape" && start) { start = null; drawing.setAttribute("visibility", "hidden"); }
    });
    if (state[name]) apply(state[name]);
  });

  // ---- sharper copies where the screen needs them -------------------------------------------------------
  function upgradeImages() {
    Array.prototype.forEach.call(form.querySelectorAll("svg image[data-srcset]"), function (im) {
      var need = im.ownerSVGElement.getBoundingClientRect().width * (window.devicePixelRatio || 1);
      var best = null;
      im.dataset.srcset.split(",").forEach(function (item) {
        var parts = item.trim().split(/\s+/), w = parseInt(parts[1], 10);
        if (!best || (best.w < need && w > best.w) || (w >= need && w < best.w)) best = { url: parts[0], w: w };
      });
      if (best && im.getAttribute("href") !== best.url) im.setAttribute("href", best.url);
    });
  }
  upgradeImages();
  window.addEventListener("resize", upgradeImages);

  // ---- text ----------------------------------------------------------------------------------------------
  textarea.value = state.text || "";
  textarea.addEventListener("input", function () { state.text = textarea.value; save(); });
  textarea.addEventListener("keydown", function (e) {
    if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      if (form.requestSubmit) form.requestSubmit(); else form.dispatchEvent(new Event("submit", { cancelable: true }));
    }
  });

  // ---- submit --------------------------------------------------------------------------------------------
  var busy = false;
  function readJSON(resp) { return resp.json().catch(function () { return {}; }); }

  async function goNext() {
    for (var delay = 500; ; delay = Math.min(delay * 2, 8000)) {
      try {
        var r = await fetch(form.dataset.claimUrl, { method: "POST", credentials: "same-origin",
                                                      headers: { "X-CSRF-Token": csrf } });
        if (r.ok) {
          var d = await readJSON(r);
          location.assign(d.task ? "/task/" + d.task.task_id : "/done");
          return;
        }
        if (r.status < 500) { location.assign("/done"); return; }
      } catch (err) { /* network: try again */ }
      show("Saved. Getting the next task…");
      await sleep(delay);
    }
  }

  form.addEventListener("submit", async function (e) {
    e.preventDefault();
    if (busy) return;
    if (!textarea.value.trim()) { show("Please write an instruction first.", true); textarea.focus(); return; }
    busy = true; button.disabled = true;
    state.text = textarea.value; save();
    var body = { submission_key: state.key, instruction: textarea.value, client_seconds: (Date.now() - t0) / 1000 };
    ["target", "receptacle"].forEach(function (n) {
      var c = state[n];
      if (c && c.candidate != null) body[n + "_candidate"] = c.candidate;
      else if (c && c.bbox) body[n + "_bbox"] = c.bbox;
    });
    show("Saving…");
    for (var attempt = 0, delay = 500; ; attempt++, delay = Math.min(delay * 2, 8000)) {
      var resp = null;
      try {
        resp = await fetch(form.dataset.submitUrl, {
          method: "POST", credentials: "same-origin",
          headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf },
          body: JSON.stringify(body)
        });
      } catch (err) { resp = null; }
      if (resp && resp.ok) { forget(); show("Saved."); return goNext(); }
      if (resp && resp.status >= 400 && resp.status < 500 && resp.status !== 408 && resp.status !== 429) {
        var data = await readJSON(resp);
        if (data.error === "already_submitted") { forget(); show("Saved."); return goNext(); }
        if (data.error === "lease_lost") { forget(); show(data.detail, true); await sleep(2500); return goNext(); }
        show((data.detail || "The server refused this") + " (" + resp.status + ")", true);
        busy = false; button.disabled = false;
        return;
      }
      show(attempt < 2 ? "Saving… (trying again)"
                       : "The server cannot be reached. Your text is kept in this browser; trying again…", true);
      await sleep(delay);
    }
  });
})();
