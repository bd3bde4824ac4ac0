// One iteration's dashboard. Every few seconds: the phase bars from GET /api/v1/iterations/{id}
// (JSON, moved by progress.js), and every other section ([data-live]: status, error, labels, the
// report, jobs) from a fresh server render of this page, swapped in only where it changed; a changed
// status, progress or job fetches it at once. The page's session cookie authenticates both. Every
// row and section is drawn by admin_iteration.html only, so the page reads without JS too.
(() => {
  "use strict";
  const REFRESH_MS = 3000;
  const FINISHED_REFRESH_MS = 15000; // eval labels still come in after done, but slowly
  const FINISHED = new Set(["done", "failed", "cancelled"]);
  const SECTIONS_EVERY = 2; // ticks: the report is heavier than the progress
  const root = document.getElementById("iteration-page");
  if (!root) return;
  const id = root.dataset.iteration;
  const state = { refreshes: 0, sectionRefreshes: 0, signature: null };
  window.dexprefsIteration = state;

  const $ = (selector, scope = document) => scope.querySelector(selector);

  function updatePhases(detail) {
    root.dataset.status = detail.status;
    window.dexprefsProgress.showPhases($("#phases"), detail.progress, (row, p) => {
      $('[data-field="state"]', row).textContent = p.state;
      row.className = `state-${p.state}`;
    });
  }

  async function preload(sources) {
    // Swap a section only once its new images are decoded: no blank frame while they load.
    await Promise.all(
      sources.map((src) => {
        const image = new Image();
        image.src = src;
        return image.decode().catch(() => undefined);
      }),
    );
  }

  async function refreshSections() {
    const response = await fetch(window.location.pathname, { credentials: "same-origin" });
    if (!response.ok) return;
    const fresh = new DOMParser().parseFromString(await response.text(), "text/html");
    for (const section of fresh.querySelectorAll("[data-live]")) {
      const current = $(`[data-live="${section.dataset.live}"]`);
      if (!current || current.outerHTML === section.outerHTML) continue;
      await preload([...section.querySelectorAll("img")].map((img) => img.getAttribute("src")));
      current.replaceWith(section); // the whole element: its own attributes too (the error's hidden)
    }
    state.sectionRefreshes += 1;
  }

  async function refresh() {
    if (!document.hidden) {
      try {
        const response = await fetch(`/api/v1/iterations/${id}`, { credentials: "same-origin" });
        if (response.ok) {
          const detail = await response.json();
          updatePhases(detail);
          // A job's heartbeat alone changes nothing on the page; any other change of a job, the
          // status or the progress fetches the sections now.
          const jobs = detail.jobs.map(({ heartbeat_at: _heartbeat, ...shown }) => shown);
          const signature = JSON.stringify([
            detail.status,
            detail.phase,
            detail.error,
            detail.progress,
            detail.updated_at,
            jobs,
          ]);
          const changed = signature !== state.signature;
          state.signature = signature;
          if (changed || state.refreshes % SECTIONS_EVERY === 0) await refreshSections();
          state.refreshes += 1;
        }
      } catch (_error) {
        // Offline for a moment, or the server restarted: try again at the next tick.
      }
    }
    window.setTimeout(refresh, FINISHED.has(root.dataset.status) ? FINISHED_REFRESH_MS : REFRESH_MS);
  }

  const button = document.getElementById("evaluate");
  const result = document.getElementById("evaluate-result");
  button.addEventListener("click", async () => {
    button.disabled = true;
    result.className = "muted";
    result.textContent = "Evaluating…";
    try {
      const response = await fetch(`/api/v1/iterations/${id}/evaluate`, {
        method: "POST",
        credentials: "same-origin",
        headers: { "Content-Type": "application/json" },
        body: "{}",
      });
      const body = await response.json().catch(() => ({}));
      if (response.ok) {
        result.className = "ok";
        result.textContent = `Eval batch #${body.batch_id}: ${body.size} pairs to label; analysis job #${body.job_id}.`;
        refreshSections().catch(() => undefined);
      } else {
        const detail = Array.isArray(body.detail) ? body.detail.map((d) => d.msg).join("; ") : body.detail;
        result.className = "error";
        result.textContent = `${response.status}: ${detail || response.statusText}`;
      }
    } catch (_error) {
      result.className = "error";
      result.textContent = "The server did not answer; try again.";
    } finally {
      button.disabled = false;
    }
  });

  window.setTimeout(refresh, REFRESH_MS);
})();
