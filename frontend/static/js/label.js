// The labeling page: shows a pair in a synced player, takes the answer by button or key, and has
// the next pair already leased and its videos loaded in a hidden second player when it does.
"use strict";

(() => {
  const config = JSON.parse(document.getElementById("label-config").textContent);
  const $ = (id) => document.getElementById(id);
  const el = {
    slots: $("slots"), task: $("task-name"), meta: $("pair-meta"), count: $("count-today"),
    play: $("btn-play"), restart: $("btn-restart"), scrub: $("scrub"), time: $("time"),
    speed: $("speed"), loop: $("loop"), gate: $("gate"), status: $("status"), empty: $("empty"),
    left: $("answer-left"), right: $("answer-right"), notSure: $("answer-not-sure"),
  };
  const answers = [el.left, el.right, el.notSure];
  let current = null;   // {pair, slot, token, shownAt}
  let upcoming = null;  // Promise of a prepared slot, or null
  let busy = false;
  let scrubbing = false;
  let retryAfter = null;  // seconds, from an empty answer: others hold pairs this labeler may get
  // Pair ids this page holds a lease on (the one shown and the prefetched one): what pagehide
  // hands back, so that another labeler is served them at once instead of after the lease expires.
  const held = new Set();

  function makeSlot() {
    const root = document.createElement("div");
    root.className = "videos";
    root.hidden = true;
    const mk = (side, key) => {
      const fig = document.createElement("figure");
      fig.className = "clip";
      const video = document.createElement("video");
      video.preload = "auto";
      video.muted = true;
      video.playsInline = true;
      video.setAttribute("aria-label", `${side} clip`);
      video.dataset.side = side;
      const cap = document.createElement("figcaption");
      cap.innerHTML = `${side[0].toUpperCase() + side.slice(1)} <kbd>${key}</kbd>`;
      fig.append(video, cap);
      root.append(fig);
      return video;
    };
    const left = mk("left", "←");
    const right = mk("right", "→");
    el.slots.append(root);
    const player = new SyncPlayer(left, right, { onTick: onTick, onPlayedThrough: onPlayedThrough });
    return { root, player };
  }

  const slots = [makeSlot(), makeSlot()];

  async function api(path, options = {}) {
    const response = await fetch(path, { credentials: "same-origin", ...options });
    if (response.status === 401) { window.location = "/login?next=/label"; throw new Error("logged out"); }
    return response;
  }

  async function leaseNext(exclude) {
    const query = exclude.length ? "?" + exclude.map((id) => `exclude=${id}`).join("&") : "";
    const response = await api(`/api/v1/pairs/next${query}`);
    if (response.status === 204) {
      const seconds = Number(response.headers.get("Retry-After"));
      retryAfter = seconds > 0 ? seconds : null;
      return null;
    }
    if (!response.ok) throw new Error(`could not get a pair (${response.status})`);
    const pair = await response.json();
    held.add(pair.pair_id);
    return pair;
  }

  async function prepare(slot, exclude) {
    const pair = await leaseNext(exclude);
    if (!pair) return null;
    try {
      await slot.player.load(pair.left.video_url, pair.right.video_url);
    } catch (err) {
      pair.loadError = err.message;
    }
    return { pair, slot };
  }

  function freeSlot() { return slots.find((s) => !current || s !== current.slot); }

  function prefetch() {
    if (!current) return;
    upcoming = prepare(freeSlot(), [current.pair.pair_id]).catch(() => null);
  }

  // `notice` is the outcome of the previous answer (a 409, "Not saved"); it stays on screen with
  // the next pair instead of being cleared with the old one.
  function show(prepared, notice = "") {
    if (current) { current.slot.player.stop(); current.slot.root.hidden = true; }
    if (!prepared) {
      current = null;
      el.empty.hidden = false;
      el.task.textContent = retryAfter ? "Waiting for pairs" : "All done";
      el.meta.textContent = "";
      setAnswerable(false);
      const waiting = retryAfter
        ? `Other labelers hold the last pairs you can answer; checking again in ${retryAfter} s.`
        : "";
      say([notice, waiting].filter(Boolean).join(" "));
      setTimeout(start, (retryAfter || 30) * 1000);
      return;
    }
    el.empty.hidden = true;
    const { pair, slot } = prepared;
    scrubbing = false;
    current = { pair, slot, token: newToken(), shownAt: performance.now() };
    slot.root.hidden = false;
    slot.player.loop = el.loop.checked;
    slot.player.setSpeed(Number(el.speed.value));
    el.task.textContent = pair.task;
    el.meta.textContent = `pair ${pair.pair_id}`;
    for (const box of document.querySelectorAll("input[name=tag]")) box.checked = false;
    if (pair.loadError) {
      say(`${notice ? notice + " " : ""}Video problem: ${pair.loadError}. You may answer Not sure or skip with ↓.`);
      setAnswerable(true);
    } else {
      say(notice);
      setAnswerable(!config.requireFullView);
      slot.player.play();
    }
    updateGate();
    prefetch();
  }

  function setAnswerable(on) {
    for (const b of answers) b.disabled = !on;
  }

  function onPlayedThrough(flags) {
    if (!current) return;
    if (flags.every(Boolean)) setAnswerable(true);
    updateGate();
  }

  function updateGate() {
    if (!current || !config.requireFullView) { el.gate.textContent = ""; return; }
    const done = current.slot.player.playedThrough.filter(Boolean).length;
    el.gate.textContent = done < 2 ? `Answers unlock after both clips have played once (${done}/2).` : "";
  }

  function onTick(player) {
    if (!current || player !== current.slot.player) return;
    const duration = player.duration || 1;
    if (!scrubbing) el.scrub.value = String(Math.round((player.currentTime / duration) * 1000));
    el.time.textContent = `${player.currentTime.toFixed(2)} / ${duration.toFixed(2)} s`;
    el.play.textContent = player.playing ? "Pause" : "Play";
  }

  function newToken() {
    if (crypto.randomUUID) return crypto.randomUUID();
    return Array.from(crypto.getRandomValues(new Uint8Array(16)), (b) => b.toString(16).padStart(2, "0")).join("");
  }

  function say(text) { el.status.textContent = text; }

  // Every try sends the same client_token, so the server stores the answer at most once however
  // many copies reach it. A network error is tried twice more; a 5xx once more, because it may be
  // transient (a transaction picked as a deadlock victim, a restart) or have come after the label
  // was stored, and the same token makes the second try safe either way.
  async function postAnswer(body) {
    const wait = (ms) => new Promise((r) => setTimeout(r, ms));
    let networkErrors = 0;
    let serverErrors = 0;
    for (;;) {
      let response;
      try {
        response = await api("/api/v1/labels", {
          method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
        });
      } catch (err) {
        if (++networkErrors === 3) throw err;
        await wait(500 * networkErrors);
        continue;
      }
      if (response.status < 500 || ++serverErrors === 2) return response;
      await wait(500);
    }
  }

  async function answer(choice) {
    if (!current || busy || answers[0].disabled) return;
    busy = true;
    setAnswerable(false);
    const body = {
      pair_id: current.pair.pair_id,
      choice,
      client_token: current.token,
      watch_ms: Math.round(performance.now() - current.shownAt),
      tags: [...document.querySelectorAll("input[name=tag]:checked")].map((b) => b.value),
    };
    try {
      const response = await postAnswer(body);
      let notice = "";
      // 200: an earlier try of this answer was stored, and its response was lost or a 5xx.
      if (response.status === 201 || response.status === 200) {
        el.count.textContent = String(Number(el.count.textContent) + 1);
        held.delete(body.pair_id);  // the server ended the lease with the answer
      } else if (response.status === 409) {
        notice = (await response.json()).detail;
        held.delete(body.pair_id);  // the lease is gone or the pair needs no more labels
      } else if (!response.ok) {
        notice = `Not saved (${response.status}): ${(await response.text()).slice(0, 200)}`;
      }
      // The prefetch may have found nothing while this answer was pending; the answer itself can
      // queue a pair (a repeat), so ask once more before saying that nothing is left.
      const prefetched = upcoming ? await upcoming : null;
      upcoming = null;
      show(prefetched || (await prepare(freeSlot(), [])), notice);
    } catch (err) {
      say(`Could not save your answer: ${err.message}. Try again.`);
      setAnswerable(true);
    } finally {
      busy = false;
    }
  }

  async function refreshCount() {
    const response = await api("/api/v1/labels/summary");
    if (response.ok) el.count.textContent = String((await response.json()).today);
  }

  async function start() {
    el.empty.hidden = true;
    try {
      show(await prepare(slots[0], []));
    } catch (err) {
      say(err.message);
    }
  }

  el.left.addEventListener("click", () => answer("left"));
  el.right.addEventListener("click", () => answer("right"));
  el.notSure.addEventListener("click", () => answer("not_sure"));
  el.play.addEventListener("click", () => current && current.slot.player.toggle());
  el.restart.addEventListener("click", () => current && current.slot.player.restart());
  el.speed.addEventListener("change", () => current && current.slot.player.setSpeed(Number(el.speed.value)));
  el.loop.addEventListener("change", () => { for (const s of slots) s.player.loop = el.loop.checked; });
  el.scrub.addEventListener("input", () => {
    if (!current) return;
    scrubbing = true;
    const p = current.slot.player;
    p.seek((Number(el.scrub.value) / 1000) * p.duration);
  });
  el.scrub.addEventListener("change", () => { scrubbing = false; });

  document.addEventListener("keydown", (event) => {
    if (event.target.matches("input[type=text], input[type=password], textarea, select")) return;
    const keys = { ArrowLeft: "left", ArrowRight: "right", ArrowDown: "not_sure" };
    if (event.key in keys) {
      event.preventDefault();
      if (!event.repeat) answer(keys[event.key]);
    } else if (event.key === " ") {
      event.preventDefault();
      if (current) current.slot.player.toggle();
    } else if (event.key === "r" || event.key === "R") {
      if (current) current.slot.player.restart();
    }
  });

  window.addEventListener("pagehide", () => {
    for (const id of held) {
      fetch(`/api/v1/pairs/${id}/lease`, { method: "DELETE", credentials: "same-origin", keepalive: true });
    }
    held.clear();
  });

  window.dexprefsLabel = { get current() { return current; }, get held() { return [...held]; }, slots };
  refreshCount();
  start();
})();
