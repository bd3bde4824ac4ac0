"""The floors of the code, read from the source: what each package may import, and where SQL lives.

* ``server/`` (the API process) imports none of torch, mujoco, sim or worker: it stays light and
  starts without the simulator.
* ``worker/training/`` (PPO, the RM, fine-tuning) imports nothing of ``server``: it is plain
  learning code that the worker glue feeds, testable without a database.
* SQL statements (``select(``, ``update(``, ``delete(``, ``insert(``, ``text(``) and
  ``session.execute`` / ``session.query`` / ``session.scalars`` / ``session.scalar`` appear only in
  ``server/repositories/``: every query has one home. ``server/db/`` (the schema and its index
  conditions) and the migrations are not queries.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from tests.conftest import ROOT

SQL_CALL = re.compile(
    r"(?<![\w.])(?<!def )(?:select|update|delete|insert|text)\(|\bsession\.(?:execute|query|scalars|scalar)\("
)
"""SQLAlchemy's statement constructors (not a method of that name: ``dict.update(``) and session queries."""
SQL_HOME = ROOT / "server" / "repositories"
SCHEMA = ROOT / "server" / "db"


def _sources(*folders: str) -> list[Path]:
    return sorted(path for folder in folders for path in (ROOT / folder).rglob("*.py"))


def _imported_roots(path: Path) -> set[str]:
    """Top-level names of every module the file imports, at any depth (also inside functions)."""
    roots: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_the_api_package_imports_no_torch_mujoco_sim_or_worker():
    offending = {
        str(path.relative_to(ROOT)): sorted(_imported_roots(path) & {"torch", "mujoco", "sim", "worker"})
        for path in _sources("server")
    }
    assert {k: v for k, v in offending.items() if v} == {}


def test_the_learning_code_imports_nothing_of_the_server():
    offending = {
        str(p.relative_to(ROOT)) for p in _sources("worker/training") if "server" in _imported_roots(p)
    }
    assert offending == set()


def _sql_lines(path: Path, root: Path = ROOT) -> list[str]:
    """Lines of ``path`` with an SQL statement or a session query; comments and docstrings skipped."""
    source = path.read_text()
    prose: set[int] = set()
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                prose |= set(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    return [
        f"{path.relative_to(root)}:{number}: {line.strip()}"
        for number, line in enumerate(source.splitlines(), start=1)
        if number not in prose and SQL_CALL.search(line.split("#", 1)[0])
    ]


def test_sql_lives_only_in_the_repositories():
    outside = [
        line
        for path in _sources("server", "worker", "dexprefs", "sim")
        if SQL_HOME not in path.parents and SCHEMA not in path.parents
        for line in _sql_lines(path)
    ]
    assert outside == [], "\n".join(outside)


def test_the_sql_check_finds_a_query_where_one_is(tmp_path):
    """The check above can fail: it sees the statements the way they are written in this code."""
    sample = ROOT / "server" / "repositories" / "jobs.py"
    assert any("select(" in line or "update(" in line for line in _sql_lines(sample))
    planted = tmp_path / "planted.py"
    planted.write_text(
        '"""select(Job) in a docstring is prose."""\n'
        "rows = session.scalars(select(Job).where(Job.id == 1))  # a query\n"
        "# session.execute(text('SELECT 1')) in a comment is not\n"
        "session.execute(update(Job))\n"
    )
    hits = [line.split(": ", 1)[1] for line in _sql_lines(planted, tmp_path)]
    assert hits == [
        "rows = session.scalars(select(Job).where(Job.id == 1))  # a query",
        "session.execute(update(Job))",
    ]
