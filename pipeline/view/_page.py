"""The live view's page: one HTML document with its CSS and script inline (no other assets).

The script reads the run's token from its own URL (``?token=...``), polls
``status.json`` and loads ``frame.jpg`` when a new frame is there, and sends teleop
actions as JSON POSTs to ``command`` with the token in the ``X-Exanav-Token`` header.
A motion key or button is held: pressing it sends the motion, releasing it (or leaving
the window) sends ``stop``, and while it is held a heartbeat goes to ``heartbeat``
every 100 ms so the server can stop the robot when the page goes away.
"""

from __future__ import annotations

__all__ = ["PAGE"]

PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>exanav live view</title>
<style>
body { font-family: system-ui, sans-serif; margin: 0; background: #1d2125; color: #e8e8e8; }
header { padding: 6px 12px; background: #2b3137; display: flex; gap: 16px; align-items: center; }
header h1 { font-size: 16px; margin: 0; }
#conn { font-size: 13px; }
main { display: flex; flex-wrap: wrap; gap: 12px; padding: 12px; }
#view { max-width: 100%; image-rendering: auto; background: #000; min-width: 320px;
        min-height: 240px; }
table { border-collapse: collapse; font-size: 14px; }
td { padding: 2px 8px; border-bottom: 1px solid #3a4148; }
td.k { color: #9aa5b1; }
#teleop button { font-size: 15px; min-width: 64px; min-height: 40px; margin: 2px;
                 background: #3a4148; color: #fff; border: 1px solid #59636e; border-radius: 4px; }
#teleop button:active, #teleop button.held { background: #2f7d32; }
#teleop .hidden { display: none; }
#message { font-size: 13px; color: #ffcc66; min-height: 1.2em; }
.keys { font-size: 12px; color: #9aa5b1; }
</style>
</head>
<body>
<header><h1>exanav live view</h1><span id="conn">connecting</span></header>
<main>
<div><img id="view" alt="the navigator's overlay of the current frame"></div>
<div>
<table id="status"></table>
<div id="teleop">
<p id="noteleop" class="keys">No teleop in this mode: the navigator drives.</p>
<div id="buttons">
<div><button data-action="forward" class="motion">&uarr; forward</button></div>
<div><button data-action="left" class="motion">&larr; left</button>
<button data-action="stop">stop</button>
<button data-action="right" class="motion">right &rarr;</button></div>
<div><button data-action="landmarks">l: landmarks</button>
<button data-action="path">p: path</button>
<button data-action="end">e: end</button><button data-action="typed">t: typed edge</button></div>
<div><button data-action="quit">q: save and quit</button></div>
<p class="keys">Hold an arrow key (or a button) to drive; release it to stop and close
the segment. Space or down: stop. l, p, e, t: switch primitive. q: save and quit.</p>
</div>
</div>
<p id="message"></p>
</div>
</main>
<script>
"use strict";
const token = new URLSearchParams(location.search).get("token") || "";
const query = "token=" + encodeURIComponent(token);
const KEYS = {ArrowUp: "forward", ArrowLeft: "left", ArrowRight: "right", ArrowDown: "stop",
              " ": "stop", l: "landmarks", p: "path", e: "end", t: "typed", q: "quit"};
const MOTION = new Set(["forward", "left", "right"]);
const LABELS = {status: "status", command: "command", mode: "mode", primitive: "primitive",
                segment: "segment", distance: "distance", confidence: "histogram confidence",
                link: "link", battery: "battery"};
let allowed = new Set();
let held = null;
let frameShown = -1;
let frameLoading = false;
const img = document.getElementById("view");
const message = document.getElementById("message");

function say(text) { message.textContent = text; }

async function post(path, body) {
  const response = await fetch(path, {method: "POST", cache: "no-store",
    headers: {"Content-Type": "application/json", "X-Exanav-Token": token},
    body: JSON.stringify(body)});
  if (!response.ok) {
    let why = response.status + " " + response.statusText;
    try { why = (await response.json()).error || why; } catch (e) { /* not JSON */ }
    say(why);
  }
  return response.ok;
}

function send(action) {
  if (!allowed.has(action)) { return; }
  post("command", {action: action}).then(function (ok) { if (ok) { say("sent " + action); } })
    .catch(function () { say("could not reach the robot's view server"); });
}

function press(action) {
  if (MOTION.has(action)) {
    if (held === action) { return; }
    held = action;
  } else {
    held = null;
  }
  markHeld();
  send(action);
}

function release(action) {
  if (held !== null && held === action) {
    held = null;
    markHeld();
    send("stop");
  }
}

function markHeld() {
  document.querySelectorAll("#buttons button").forEach(function (b) {
    b.classList.toggle("held", b.dataset.action === held);
  });
}

function heartbeat() {
  if (held !== null) { post("heartbeat", {held: held}).catch(function () {}); }
}

function statusCell(key) {
  let row = document.getElementById("row-" + key);
  if (row === null) {
    row = document.getElementById("status").insertRow();
    row.id = "row-" + key;
    const k = row.insertCell(); k.className = "k"; k.textContent = LABELS[key];
    row.insertCell().className = "v";
  }
  return row.cells[1];
}

function renderStatus(s) {
  for (const key of Object.keys(LABELS)) {
    statusCell(key).textContent =
      (s.fields && s.fields[key] !== undefined) ? s.fields[key] : "n/a";
  }
  allowed = new Set(s.teleop || []);
  document.getElementById("noteleop").classList.toggle("hidden", allowed.size > 0);
  document.getElementById("buttons").classList.toggle("hidden", allowed.size === 0);
  document.querySelectorAll("#buttons button").forEach(function (b) {
    b.classList.toggle("hidden", !allowed.has(b.dataset.action));
  });
}

function showFrame(n) {
  if (n < 0 || n === frameShown || frameLoading) { return; }
  frameLoading = true;
  img.onload = img.onerror = function () { frameLoading = false; };
  frameShown = n;
  img.dataset.frame = String(n);
  img.src = "frame.jpg?" + query + "&n=" + n;
}

async function poll() {
  try {
    const response = await fetch("status.json?" + query, {cache: "no-store"});
    if (response.ok) {
      const s = await response.json();
      document.getElementById("conn").textContent = s.index < 0 ?
        "waiting for the first frame" : "frame " + s.index + ", t " + s.t.toFixed(1) + " s";
      renderStatus(s);
      showFrame(s.frame);
    } else {
      document.getElementById("conn").textContent = "refused (" + response.status +
        "): open the URL printed on the terminal";
    }
  } catch (e) {
    document.getElementById("conn").textContent = "run ended or server unreachable";
  }
  setTimeout(poll, 150);
}

document.addEventListener("keydown", function (event) {
  const action = KEYS[event.key];
  if (action === undefined || event.repeat || event.ctrlKey || event.metaKey || event.altKey) {
    return;
  }
  event.preventDefault();
  press(action);
});
document.addEventListener("keyup", function (event) {
  const action = KEYS[event.key];
  if (action !== undefined) { release(action); }
});
window.addEventListener("blur", function () { if (held !== null) { release(held); } });
document.querySelectorAll("#buttons button").forEach(function (b) {
  const action = b.dataset.action;
  if (b.classList.contains("motion")) {
    b.addEventListener("pointerdown", function () { press(action); });
    for (const name of ["pointerup", "pointerleave", "pointercancel"]) {
      b.addEventListener(name, function () { release(action); });
    }
  } else {
    b.addEventListener("click", function () { press(action); });
  }
});
setInterval(heartbeat, 100);
poll();
</script>
</body>
</html>
"""
