// One iteration's dashboard. Every few seconds: the phase bars, status and jobs from
// GET /api/v1/iterations/{id} (JSON), and the report sections ([data-live]) from a fresh server
// render of this page, swapped in only where they changed. The page's session cookie
// authenticates both. The first paint is the server's, so the page reads without JS too.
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
  const words = (value) => (value || "–").replaceAll("_", " ");

  function cell(tag, text, className) {
    const el = document.createElement(tag);
    el.textContent = text;
    if (className) el.className = className;
    return el;
  }

  function updateProgress(detail) {
    root.dataset.status = detail.status;
    $('[data-field="status"]', root).textContent = detail.status;
    $('[data-field="phase"]', root).textContent = words(detail.phase);
    const error = $('[data-field="error"]', root);
    error.textContent = detail.error || "";
    error.hidden = !detail.error;
    for (const p of detail.progress) {
      const row = $(`#phases tr[data-phase="${p.phase}"]`);
      if (!row) continue;
      const bar = $("progress", row);
      bar.max = Math.max(p.total, 1);
      bar.value = p.current;
      bar.setAttribute("aria-label", `${words(p.phase)}: ${p.current} of ${p.total}`);
      $('[data-field="count"]', row).textContent = `${p.current} / ${p.total}`;
      $('[data-field="state"]', row).textContent = p.state;
      row.className = `state-${p.state}`;
    }
  }

  function renderJobs(jobs) {
    const body = $("#jobs tbody");
    $("#jobs-count").textContent = `(${jobs.length})`;
    const rows = jobs.map((job) => {
      const row = document.createElement("tr");
      row.dataset.job = job.id;
      row.className = `job-${job.status}`;
      const head = cell("th", String(job.id));
      head.scope = "row";
      const message = document.createElement("td");
      message.className = "message";
      if (job.error) {
        const span = cell("span", job.error.length > 300 ? `${job.error.slice(0, 297)}...` : job.error, "error");
        span.title = job.error;
        message.append(span);
      } else {
        message.append(cell("span", job.message || "", "muted"));
      }
      row.append(
        head,
        cell("td", job.kind, "mono"),
        cell("td", job.target_id === null ? "–" : String(job.target_id)),
        cell("td", job.status),
        cell("td", job.total ? `${job.current} / ${job.total}` : "–"),
        cell("td", String(job.attempts)),
        message,
      );
      return row;
    });
    if (!rows.length) {
      const empty = cell("td", "No jobs yet.", "muted");
      empty.colSpan = 7;
      const row = document.createElement("tr");
      row.append(empty);
      rows.push(row);
    }
    body.replaceChildren(...rows);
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
      if (!current || current.innerHTML === section.innerHTML) continue;
      await preload([...section.querySelectorAll("img")].map((img) => img.getAttribute("src")));
      current.innerHTML = section.innerHTML;
    }
    state.sectionRefreshes += 1;
  }

  async function refresh() {
    if (!document.hidden) {
      try {
        const response = await fetch(`/api/v1/iterations/${id}`, { credentials: "same-origin" });
        if (response.ok) {
          const detail = await response.json();
          updateProgress(detail);
          renderJobs(detail.jobs);
          const signature = JSON.stringify([detail.status, detail.phase, detail.progress, detail.updated_at]);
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
