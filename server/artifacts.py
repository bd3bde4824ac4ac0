"""The artifact store: a folder of trajectories, videos, checkpoints and reward models.

Rows store paths relative to the store's root; nothing outside the root can be read or written
through it, whatever a stored or requested path says.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path, PurePosixPath

CHECKPOINT_FILES = ("model.safetensors", "config.json", "state.json")
"""The files of a policy checkpoint folder (``worker/training/ppo/checkpoints.py`` writes them)."""


def missing_checkpoint_files(folder: Path) -> list[str]:
    """The :data:`CHECKPOINT_FILES` that ``folder`` lacks; empty for a complete policy checkpoint.
    Raises OSError when the file system cannot look (e.g. a name longer than it allows)."""
    return [name for name in CHECKPOINT_FILES if not (folder / name).is_file()]


class UnsafePathError(ValueError):
    """A relative path that would leave the artifact folder."""


class ArtifactStore:
    def __init__(self, root: Path | str) -> None:
        self.root = Path(root).resolve()

    def path(self, relative: str) -> Path:
        """The absolute path of ``relative`` inside the store; refuses anything that escapes it."""
        parts = PurePosixPath(relative.replace("\\", "/"))
        if "\x00" in relative or parts.is_absolute() or ".." in parts.parts or not parts.parts:
            raise UnsafePathError(f"path {relative!r} is not inside the artifact folder")
        resolved = (self.root / parts).resolve()
        if not resolved.is_relative_to(self.root):
            raise UnsafePathError(f"path {relative!r} is not inside the artifact folder")
        return resolved

    def write_bytes(self, relative: str, data: bytes) -> Path:
        """Write atomically (temp file + rename) so a reader never sees half a file."""
        target = self.path(relative)
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.tmp{os.getpid()}")
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
        return target

    def move_in(self, source: Path, relative: str) -> Path:
        target = self.path(relative)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(source), target)
        return target

    def delete_tree(self, relative: str) -> None:
        target = self.path(relative)
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        elif target.exists():
            target.unlink()

    def exists(self, relative: str) -> bool:
        try:
            return self.path(relative).is_file()
        except UnsafePathError:
            return False
