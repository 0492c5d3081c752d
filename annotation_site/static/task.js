// The task page: box re-selection (click a candidate, or drag to draw), the text kept in localStorage until the
// server has confirmed it, an idempotent submit (one client-made key per task, sent again on every retry, after
// the wait a 503's Retry-After asks while the server's database is unavailable), the time left with a warning
// near the end, the reservation renewed while the worker types (bounded by the study), and a text the task could
// not take (saved from another tab, or lost when its time ran out) kept with a copy button. On the page of a task
// that takes no text (task_state.html) it shows the text kept in this browser.
(function () {
  "use strict";
  function storeKeyOf(id) { return "ltrrie:task:" + id; }
  function loadStored(id) {
    try { return JSON.parse(localStorage.getItem(storeKeyOf(id))); } catch (e) { return null; }
  }
  function forgetStored(id) {
    try { localStorage.removeItem(storeKeyOf(id)); } catch (e) { /* ignore */ }
  }
  (function prune() {  // texts of tasks left weeks ago (a closed tab) do not pile up in the browser
    try {
      for (var i = localStorage.length - 1; i >= 0; i--) {
        var k = localStorage.key(i);
        if (k && k.indexOf("ltrrie:task:") === 0) {
          var v = JSON.parse(localStorage.getItem(k));
          if (v && typeof v.at !== "number") { v.at = Date.now(); localStorage.setItem(k, JSON.stringify(v)); }
          else if (!v || v.at < Date.now() - 14 * 86400000) localStorage.removeItem(k);
        }
      }
    } catch (e) { /* storage off: nothing kept */ }
  })();

  // ---- the kept text: shown with a copy button ------------------------------------------------------------
  var kept = document.getElementById("kept");
  function copyText(text, done) {
    function fallback() {
      var ta = document.getElementById("kept-text");
      ta.focus(); ta.select();
      var ok = false;
      try { ok = document.execCommand("copy"); } catch (e) { ok = false; }
      done(ok);
    }
    if (navigator.clipboard && navigator.clipboard.writeText) {
      navigator.clipboard.writeText(text).then(function () { done(true); }, fallback);
    } else {
      fallback();
    }
  }
  function showKept(title, detail, stored, yours) {
    if (!kept) return;
    if (title != null) document.getElementById("kept-title").textContent = title;
    if (detail != null) document.getElementById("kept-detail").textContent = detail;
    var box = document.getElementById("kept-stored-box");
    box.hidden = stored == null;
    if (stored != null) document.getElementById("kept-stored").textContent = stored;
    document.getElementById("kept-text").value = yours;
    kept.hidden = false;
  }
  if (kept) {
    var copyButton = document.getElementById("kept-copy");
    copyButton.hidden = false;
    copyButton.addEventListener("click", function () {
      copyText(document.getElementById("kept-text").value, function (ok) {
        document.getElementById("kept-copied").textContent = ok ? "Copied." : "Select the text and copy it (Ctrl+C).";
      });
    });
  }

  var form = document.getElementById("task-form");
  if (!form) {  // a task that takes no text: show what this browser kept for it
    if (!kept) return;
    var id = kept.dataset.taskId, mine = loadStored(id);
    var storedEl = document.getElementById("stored-text");
    var saved = storedEl ? storedEl.textContent.trim() : null;
    if (mine && typeof mine.text === "string" && mine.text.trim() && mine.text.trim() !== saved) {
      showKept(null, null, null, mine.text);
    } else if (kept.hidden) {
      forgetStored(id);  // nothing of it is lost
    }
    var next = document.getElementById("next-form");
    if (next) next.addEventListener("submit", function () { forgetStored(id); });
    return;
  }
  var taskId = form.dataset.taskId;
  var csrf = form.dataset.csrf;
  var storeKey = storeKeyOf(taskId);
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
  function load() { return loadStored(taskId); }
  function save() {
    state.at = Date.now();
    try { localStorage.setItem(storeKey, JSON.stringify(state)); } catch (e) { /* private mode: keep in memory */ }
  }
  function forget() { forgetStored(taskId); }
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
    // a mouse or pen drags a box at once; a finger only taps (a swipe scrolls the page) until "Draw a box"
    var drawButton = fig.querySelector(".draw");
    var drawMode = false;
    function setDrawMode(on) {
      drawMode = on;
      fig.classList.toggle("draw-mode", on);
      drawButton.setAttribute("aria-pressed", on ? "true" : "false");
      drawButton.textContent = on ? "Cancel drawing" : "Draw a box";
    }
    drawButton.addEventListener("click", function () { setDrawMode(!drawMode); });
    var start = null, startClient = null, startCand = null, dragging = false, tapOnly = false;
    svg.addEventListener("pointerdown", function (e) {
      if (e.button !== 0) return;
      start = toImage(e); startClient = [e.clientX, e.clientY];
      startCand = e.target.closest ? e.target.closest(".cand") : null;
      dragging = false;
      tapOnly = e.pointerType === "touch" && !drawMode;
      if (tapOnly) return;  // the browser may take it for a scroll (then pointercancel)
      try { svg.setPointerCapture(e.pointerId); } catch (err) { /* old browsers */ }
      e.preventDefault();
    });
    svg.addEventListener("pointermove", function (e) {
      if (!start) return;
      var moved = Math.hypot(e.clientX - startClient[0], e.clientY - startClient[1]);
      if (tapOnly) { if (moved > 10) start = null; return; }
      if (!dragging && moved > 5) dragging = true;
      if (dragging) { setRect(drawing, span(start, toImage(e))); drawing.setAttribute("visibility", "visible"); }
    });
    function finish(e) {
      if (!start) return;
      drawing.setAttribute("visibility", "hidden");
      if (dragging) {
        var b = span(start, toImage(e)).map(function (v) { return Math.round(v * 10) / 10; });
        if (b[2] - b[0] >= 4 && b[3] - b[1] >= 4) { apply({ bbox: b }); setDrawMode(false); }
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
  form.addEventListener("keydown", function (e) {  // anywhere in the form: the text box or a focused box
    if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) {
      e.preventDefault();
      e.stopPropagation();
      if (form.requestSubmit) form.requestSubmit(); else form.dispatchEvent(new Event("submit", { cancelable: true }));
    }
  }, true);

  // ---- a task that can't take this text any more ---------------------------------------------------------
  var closed = false;
  function refused(data) {
    closed = true;
    var mine = textarea.value;
    if (data.error === "already_submitted" && typeof data.instruction === "string"
        && data.instruction.trim() === mine.trim()) {
      forget(); show("Saved."); return goNext();  // the other tab saved this same text
    }
    state.text = mine; save();  // kept in this browser too, until the worker moves on
    form.classList.add("closed");
    textarea.disabled = true; button.disabled = true;
    timeEl.hidden = true;
    if (data.error === "already_submitted") {
      showKept("Already saved from another tab",
               "This task was already saved from another tab or window, with the text below. The text of this " +
               "tab was not saved: copy it if you want to keep it.",
               typeof data.instruction === "string" ? data.instruction : null, mine);
    } else {
      showKept("Time ran out",
               "The time for this task ran out and it was given to someone else, so your text was not saved. " +
               "Copy it if you want to keep it.", null, mine);
    }
    show("");
    document.getElementById("kept-copy").focus();
  }
  document.getElementById("kept-next").addEventListener("click", function () {
    forget(); goNext();
  });

  // ---- time left, and the reservation renewed while the worker is active ----------------------------------
  var timeEl = document.getElementById("time-left");
  var skew = Number(form.dataset.serverNow) * 1000 - Date.now();  // server clock - this clock
  var expiresAt = Number(form.dataset.expiresAt) * 1000;
  var maxExpiresAt = Number(form.dataset.maxExpiresAt) * 1000;
  var leaseMs = Number(form.dataset.leaseSeconds) * 1000;
  var warnMs = Math.min(120000, leaseMs / 2);  // warn in the last 2 minutes (half the lease when it is short)
  var lastActivity = 0, lastRenewal = Date.now(), lastTry = 0, renewing = false, warned = "";
  ["input", "keydown", "pointerdown"].forEach(function (ev) {
    form.addEventListener(ev, function () { lastActivity = Date.now(); }, true);
  });
  function clock(ms) {
    var s = Math.max(0, Math.ceil(ms / 1000)), m = Math.floor(s / 60);
    s -= m * 60;
    return m + ":" + (s < 10 ? "0" : "") + s;
  }
  async function renew() {
    renewing = true; lastTry = Date.now();
    try {
      var r = await fetch(form.dataset.heartbeatUrl, { method: "POST", credentials: "same-origin",
                                                       headers: { "X-CSRF-Token": csrf } });
      var d = await readJSON(r);
      if (r.ok) {
        lastRenewal = Date.now();
        skew = d.now * 1000 - Date.now();
        expiresAt = d.expires_at * 1000; maxExpiresAt = d.max_expires_at * 1000;
        if (d.renewed && warned) { warned = ""; show(""); }
      } else if (r.status === 409 && !busy && !closed) {
        refused(d);
      }
    } catch (err) { /* network: try again on a later tick */ }
    renewing = false;
  }
  function tick() {
    if (closed) return;
    var left = expiresAt - (Date.now() + skew);
    var canRenew = maxExpiresAt - expiresAt > 1000;
    timeEl.hidden = false;
    timeEl.textContent = left > 0 ? clock(left) + " left" : "Time is up";
    timeEl.classList.toggle("warn", left < warnMs);
    if (!busy && !renewing && canRenew && left < leaseMs / 2 && lastActivity > lastRenewal
        && Date.now() - lastTry > Math.min(3000, leaseMs / 4)) {  // a failed try is retried, not hammered
      renew();
    }
    var kind = left <= 0 ? "up" : left < warnMs ? "soon" : "";
    if (kind && kind !== warned && !busy && !(canRenew && lastActivity > lastRenewal)) {
      warned = kind;
      show(kind === "soon" ? "Less than " + clock(warnMs) + " left for this task: please submit soon." +
                             (canRenew ? " Working on it keeps it reserved." : "")
                           : "The time for this task is up: submit now, before it is given to someone else.", true);
    }
  }
  tick();
  setInterval(tick, 1000);

  // ---- submit --------------------------------------------------------------------------------------------
  var busy = false;
  function readJSON(resp) { return resp.json().catch(function () { return {}; }); }
  function retryable(resp) {  // no answer, a server error, a timeout, too many requests: the same request again
    return !resp || resp.status >= 500 || resp.status === 408 || resp.status === 429;
  }
  // the wait before the next try: what the server asks (Retry-After, a 503 while its database is unavailable,
  // a 429), else the backoff; with up to a fifth more at random, so that many pages do not come back at once
  function waitMs(resp, backoff) {
    var asked = resp ? Number(resp.headers.get("Retry-After")) : NaN;
    var ms = isFinite(asked) && asked > 0 ? Math.min(asked, 60) * 1000 : backoff;
    return Math.round(ms * (1 + Math.random() / 5));
  }
  function seconds(ms) { var s = Math.max(1, Math.round(ms / 1000)); return s + (s === 1 ? " second" : " seconds"); }

  async function goNext() {
    for (var delay = 500; ; delay = Math.min(delay * 2, 8000)) {
      var r = null;
      try {
        r = await fetch(form.dataset.claimUrl, { method: "POST", credentials: "same-origin",
                                                  headers: { "X-CSRF-Token": csrf } });
        if (r.ok) {
          var d = await readJSON(r);
          location.assign(d.task ? "/task/" + d.task.task_id : "/done");
          return;
        }
        if (!retryable(r)) { location.assign("/done"); return; }
      } catch (err) { r = null; /* network: try again */ }
      var wait = waitMs(r, delay);
      show(r && r.status === 503 ? "Saved. The server is busy: getting the next task in " + seconds(wait) + "…"
                                 : "Saved. Getting the next task…");
      await sleep(wait);
    }
  }

  form.addEventListener("submit", async function (e) {
    e.preventDefault();
    if (busy || closed) return;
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
      if (resp && resp.ok) { closed = true; forget(); show("Saved."); return goNext(); }
      if (!retryable(resp)) {
        var data = await readJSON(resp);
        if (data.error === "already_submitted" || data.error === "lease_lost") return refused(data);
        show((data.detail || "The server refused this.") + " (error " + resp.status + ")", true);
        busy = false; button.disabled = false;
        return;
      }
      // not stored: the text stays in this browser (and on the page) and the same submission (same key) goes
      // again until the server has it; a 503 is the server's database away for a while (a full disk, a restart)
      var wait = waitMs(resp, delay);
      if (resp && (resp.status === 503 || resp.status === 429)) {
        show("The server is busy: your text is kept in this browser, retrying in " + seconds(wait) + "…", true);
      } else {
        show(attempt < 2 ? "Saving… (trying again)"
                         : "The server cannot be reached. Your text is kept in this browser; trying again…", true);
      }
      await sleep(wait);
    }
  });
})();
