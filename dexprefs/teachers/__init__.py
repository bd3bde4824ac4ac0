"""Synthetic teachers (docs/teachers.md): labeler accounts driven by a program through the public HTTP API.

A teacher scores each trajectory of a leased pair with a hidden criterion computed from the
arrays it downloads (`criteria`), answers with the B-Pref noise models (`noise.Teacher`) and posts
the label exactly as the labeling page does (`client`, `runner`). It never touches the database;
its parameters live in its account's ``profile`` and so travel with its labels into the export.

Imports numpy and httpx only: no torch, no MuJoCo, no server code. See ``docs/teachers.md``.
"""

from dexprefs.teachers.client import ApiError, TeacherClient, create_teacher_account, login
from dexprefs.teachers.criteria import (
    BUILT_IN,
    CriterionError,
    criteria,
    evaluate_criterion,
    register_criterion,
    resolve_criterion,
)
from dexprefs.teachers.noise import Decision, Teacher
from dexprefs.teachers.runner import TeacherError, TeachStats, run_teacher
from dexprefs.teachers.spec import SpecError, TeacherSpec, parse_teacher_spec, parse_teacher_specs

__all__ = [
    "BUILT_IN",
    "ApiError",
    "CriterionError",
    "Decision",
    "SpecError",
    "TeachStats",
    "Teacher",
    "TeacherClient",
    "TeacherError",
    "TeacherSpec",
    "create_teacher_account",
    "criteria",
    "evaluate_criterion",
    "login",
    "parse_teacher_spec",
    "parse_teacher_specs",
    "register_criterion",
    "resolve_criterion",
    "run_teacher",
]
