// The iterations dashboard: refresh the progress bars from GET /api/v1/iterations (the page's
// session cookie authenticates the call). A new iteration, or one whose status changed (a finished
// RM brings its validation accuracy), reloads the page to get its row from the server.
(() => {
  "use strict";
  const REFRESH_MS = 3000;
  const table = document.getElementById("iterations");
  if (!table) return;

  function update(iteration) {
    const row = table.querySelector(`tr[data-iteration="${iteration.id}"]`);
    if (!row) return false;
    const status = row.querySelector('[data-field="status"]');
    if (status.textContent !== iteration.status) return false;
    row.querySelector('[data-field="phase"]').textContent = iteration.phase || "–";
    row.querySelector('[data-field="error"]').textContent = iteration.error || "";
    for (const p of iteration.progress) {
      const cell = row.querySelector(`[data-phase="${p.phase}"]`);
      if (!cell) continue;
      const bar = cell.querySelector("progress");
      bar.max = Math.max(p.total, 1);
      bar.value = p.current;
      cell.querySelector("span").textContent = `${p.current} / ${p.total}`;
      if (p.phase === "labeling") {
        row.querySelector('[data-field="train-labels"]').textContent = `${p.current} / ${p.total}`;
      }
    }
    return true;
  }

  async function refresh() {
    try {
      const response = await fetch("/api/v1/iterations", { credentials: "same-origin" });
      if (response.ok) {
        const body = await response.json();
        if (!body.data.every(update)) {
          window.location.reload();
          return;
        }
      }
    } catch (_error) {
      // Offline for a moment: try again at the next tick.
    }
    window.setTimeout(refresh, REFRESH_MS);
  }
  window.setTimeout(refresh, REFRESH_MS);
})();
