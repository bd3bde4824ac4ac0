// The phase bars of /admin and /admin/iterations/{id}. The server draws them: per phase, one
// [data-phase] element holding a <progress> and a [data-field="count"] ("current / total"). The
// pages' refresh moves them to the numbers of GET /api/v1/iterations[/{id}] with this one function.
(() => {
  "use strict";

  // progress: the JSON's PhaseProgress list. each(element, p), if given, runs after each phase's bar
  // moved, for what only one page shows (the iteration page's state column).
  function showPhases(scope, progress, each) {
    for (const p of progress) {
      const element = scope.querySelector(`[data-phase="${p.phase}"]`);
      if (!element) continue;
      const bar = element.querySelector("progress");
      bar.max = Math.max(p.total, 1);
      bar.value = p.current;
      // A bar drawn with data-label names its numbers, as admin_iteration.html's bar() writes it.
      if (bar.dataset.label) bar.setAttribute("aria-label", `${bar.dataset.label}: ${p.current} of ${p.total}`);
      element.querySelector('[data-field="count"]').textContent = `${p.current} / ${p.total}`;
      if (each) each(element, p);
    }
  }

  window.dexprefsProgress = { showPhases };
})();
