// The iterations dashboard: refresh the progress bars from GET /api/v1/iterations (the page's
// session cookie authenticates the call) with progress.js. A new iteration, or one whose status
// changed (a finished RM brings its validation accuracy), reloads the page to get its row from the
// server: every row is drawn by admin.html only.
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
    window.dexprefsProgress.showPhases(row, iteration.progress, (_cell, p) => {
      if (p.phase === "labeling") {
        row.querySelector('[data-field="train-labels"]').textContent = `${p.current} / ${p.total}`;
      }
    });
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
