"""Encoding of rendered frames with PyAV: H.264 / VP9 clips, posters, and reading a clip back.

* H.264 (libx264, yuv420p, ``+faststart`` MP4) by default; VP9 WebM (libvpx-vp9) as an option.  Both play
  in Chromium.  The codec follows ``VideoConfig.codec`` or the file suffix (``.mp4`` / ``.webm``).
* :class:`VideoWriter` flips, converts RGB->YUV, encodes and muxes on its own thread, fed through a
  bounded queue, so the caller's thread can render the next frame meanwhile (``sim.video.render_clip``).
* A poster image (JPEG by default, or PNG) per clip, from a chosen frame.
* Atomic output: the clip and poster are written under temporary names and renamed when complete, so a
  clip that exists is a complete clip (the worker's idempotency check relies on this).
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
import time
from dataclasses import asdict, dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

import av
import numpy as np
from av.video.stream import VideoStream

if TYPE_CHECKING:
    from sim.cameras import FittedCamera

__all__ = ["ClipInfo", "VideoConfig", "VideoWriter", "clip_info", "encode_frames", "poster_index"]
__all__ += ["poster_path_for", "probe_clip", "write_poster"]

Codec = Literal["h264", "vp9"]
PosterFormat = Literal["jpeg", "png", "none"]
_CONTAINER = {"h264": "mp4", "vp9": "webm"}
_ENCODER = {"h264": "libx264", "vp9": "libvpx-vp9"}


@dataclass(frozen=True)
class VideoConfig:
    """Encoding settings.  ``codec=None`` picks from the output suffix (``.webm`` -> vp9, else h264).

    ``keyframe_interval`` (frames; default one per second of playback) keeps seeking and the labeling
    page's frame-locked scrubbing snappy.  ``threads`` is the encoder thread count (0 = the encoder chooses; 1, the default, costs the least CPU per frame, and one thread at ~300 fps outruns the CPU renderer).
    """

    fps: int = 30
    codec: Codec | None = None
    crf: int | None = None  # None: 23 for h264, 32 for vp9
    preset: str = "veryfast"  # x264 preset; for vp9 the speed is set by ``vp9_cpu_used``
    vp9_cpu_used: int = 8
    keyframe_interval: int | None = None
    threads: int = 1  # x264 threads: 1 is cheapest per frame; raise it where rendering outruns ~300 fps
    poster: PosterFormat = "jpeg"
    poster_frame: float = 0.0  # fraction of the clip: 0 = first frame, 0.5 = middle
    poster_quality: int = 3  # JPEG qscale, 2 (best) .. 31
    queue_size: int = 16

    def __post_init__(self) -> None:
        if self.fps <= 0:
            raise ValueError("fps must be > 0")
        if self.codec not in (None, "h264", "vp9"):
            raise ValueError(f"codec must be h264 or vp9, got {self.codec!r}")
        if self.poster not in ("jpeg", "png", "none"):
            raise ValueError(f"poster must be jpeg, png or none, got {self.poster!r}")
        if not 0.0 <= self.poster_frame <= 1.0:
            raise ValueError("poster_frame is a fraction in [0, 1]")

    def codec_for(self, path: Path) -> Codec:
        if self.codec is not None:
            return self.codec
        return "vp9" if path.suffix.lower() == ".webm" else "h264"


@dataclass(frozen=True)
class ClipInfo:
    """What was written.  Timings are wall-clock seconds; ``pipeline_fps`` = frames / ``wall_s``."""

    path: str
    poster_path: str | None
    codec: str
    container: str
    pix_fmt: str
    width: int
    height: int
    fps: int
    num_frames: int
    duration_s: float
    bytes: int
    backend: str | None = None
    camera: dict[str, Any] | None = None
    render_s: float = 0.0
    encode_s: float = 0.0
    wall_s: float = 0.0
    pipeline_fps: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def poster_path_for(clip_path: str | os.PathLike[str], fmt: PosterFormat = "jpeg") -> Path:
    """``clip.mp4`` -> ``clip.jpg`` (or ``.png``)."""
    p = Path(clip_path)
    return p.with_suffix(".png" if fmt == "png" else ".jpg")


def write_poster(
    frame: np.ndarray, path: str | os.PathLike[str], fmt: PosterFormat = "jpeg", quality: int = 3
) -> Path:
    """Write an RGB ``[h, w, 3]`` uint8 frame (top row first) as a JPEG or PNG (encoded with PyAV)."""
    out = Path(path)
    arr = np.ascontiguousarray(frame, dtype=np.uint8)
    vf = av.VideoFrame.from_ndarray(arr, format="rgb24")
    if fmt == "png":
        ctx = av.CodecContext.create("png", "w")
        ctx.pix_fmt = "rgb24"
    elif fmt == "jpeg":
        ctx = av.CodecContext.create("mjpeg", "w")
        ctx.pix_fmt = "yuvj420p"
        ctx.options = {"qmin": str(quality), "qmax": str(quality)}
        vf = vf.reformat(format="yuvj420p")
    else:
        raise ValueError(f"poster format must be jpeg or png, got {fmt!r}")
    ctx.width = arr.shape[1]
    ctx.height = arr.shape[0]
    ctx.time_base = Fraction(1, 1)
    data = b"".join(bytes(p) for p in [*ctx.encode(vf), *ctx.encode(None)])
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, out)
    return out


_STOP = object()


class VideoWriter:
    """Encode frames on a background thread.  ``write()`` queues an RGB ``[h, w, 3]`` uint8 frame
    (``bottom_up=True`` for frames straight from ``glReadPixels``) and returns at once unless the queue
    is full; ``close()`` drains the queue, finishes the file, writes the poster of frame
    ``poster_index`` (unless ``config.poster == "none"``; ``poster_path`` says where) and only then
    renames the clip into place, so a clip that exists is complete and has its poster.

    Use as a context manager; on an exception the partial file is removed.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        width: int,
        height: int,
        config: VideoConfig | None = None,
        *,
        poster_index: int | None = None,
    ) -> None:
        self.config = config or VideoConfig()
        self.path = Path(path)
        self.codec: Codec = self.config.codec_for(self.path)
        if width % 2 or height % 2:
            raise ValueError("yuv420p needs an even width and height")
        self.width, self.height = width, height
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(
            f".{self.path.stem}.tmp{os.getpid()}-{threading.get_ident()}{self.path.suffix}"
        )
        self._poster_index = poster_index
        self.poster_path: Path | None = None
        self._poster: np.ndarray | None = None
        self._last: tuple[np.ndarray, bool] | None = None
        self._q: queue.Queue[Any] = queue.Queue(maxsize=max(1, self.config.queue_size))
        self._error: BaseException | None = None
        self.frames = 0
        self.encode_s = 0.0
        self._closed = False
        self._container = self._open()
        self._thread = threading.Thread(target=self._run, name="video-encoder", daemon=True)
        self._thread.start()

    def _open(self) -> Any:
        cfg = self.config
        fmt = _CONTAINER[self.codec]
        opts = {"movflags": "+faststart"} if fmt == "mp4" else {}
        container = av.open(str(self._tmp), mode="w", format=fmt, options=opts)
        stream = cast(VideoStream, container.add_stream(_ENCODER[self.codec], rate=cfg.fps))
        stream.width = self.width
        stream.height = self.height
        stream.pix_fmt = "yuv420p"
        gop = cfg.keyframe_interval or cfg.fps
        stream.codec_context.gop_size = gop
        if self.codec == "h264":
            crf = 23 if cfg.crf is None else cfg.crf
            stream.options = {
                "crf": str(crf),
                "preset": cfg.preset,
                "profile": "high",
                "keyint": str(gop),
                "threads": str(cfg.threads),
            }
        else:
            crf = 32 if cfg.crf is None else cfg.crf
            stream.options = {
                "crf": str(crf),
                "b": "0",
                "deadline": "realtime",
                "cpu-used": str(cfg.vp9_cpu_used),
                "row-mt": "1",
                "threads": str(cfg.threads or os.cpu_count() or 1),
            }
        self._stream = stream
        return container

    # -- producer side ------------------------------------------------------------------------------
    def write(self, frame: np.ndarray, *, bottom_up: bool = False) -> None:
        if self._closed:
            raise RuntimeError("writer is closed")
        if self._error is not None:
            raise RuntimeError(f"video encoding failed: {self._error}") from self._error
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be uint8 [{self.height}, {self.width}, 3], got {frame.dtype} {frame.shape}"
            )
        self._q.put((frame, bottom_up))

    # -- consumer side ------------------------------------------------------------------------------
    def _run(self) -> None:
        stream = self._stream
        flip_buf: np.ndarray | None = None
        while True:
            item = self._q.get()
            if item is _STOP:
                break
            if self._error is not None:
                continue  # keep draining until _STOP so a producer never blocks on a full queue
            try:
                frame, bottom_up = item
                t0 = time.perf_counter()
                if bottom_up:  # flip into one reused buffer: a single copy per frame
                    if flip_buf is None:
                        flip_buf = np.empty_like(frame)
                    np.copyto(flip_buf, frame[::-1])
                    rgb = flip_buf
                else:
                    rgb = np.ascontiguousarray(frame)
                if self._poster_index is not None and self.frames == self._poster_index:
                    self._poster = rgb.copy()
                self._last = (frame, bottom_up)
                # zero-copy view; encode() converts it to yuv420p before returning, so reuse is safe
                vf = av.VideoFrame.from_numpy_buffer(rgb, format="rgb24")
                vf.pts = self.frames
                for packet in stream.encode(vf):
                    self._container.mux(packet)
                self.frames += 1
                self.encode_s += time.perf_counter() - t0
            except BaseException as exc:  # noqa: BLE001 - re-raised on the producer side
                self._error = exc

    def close(self) -> Path:
        """Finish the file; returns the final path.  Raises if encoding failed."""
        if self._closed:
            return self.path
        self._closed = True
        self._q.put(_STOP)
        self._thread.join()
        try:
            if self._error is not None:
                raise RuntimeError(f"video encoding failed: {self._error}") from self._error
            if self.frames == 0:
                raise ValueError("no frames were written")
            t0 = time.perf_counter()
            for packet in self._stream.encode(None):
                self._container.mux(packet)
            self._container.close()
            self.encode_s += time.perf_counter() - t0
            cfg = self.config
            if cfg.poster != "none" and self._poster_index is not None and self.poster_frame is not None:
                # the poster goes first: a clip that exists always has its poster
                self.poster_path = write_poster(
                    self.poster_frame, poster_path_for(self.path, cfg.poster), cfg.poster, cfg.poster_quality
                )
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        self._closed = True
        with contextlib.suppress(Exception):
            self._container.close()
        self._tmp.unlink(missing_ok=True)

    @property
    def poster_frame(self) -> np.ndarray | None:
        if self._poster is not None:
            return self._poster
        if self._last is None:
            return None
        frame, bottom_up = self._last
        return np.ascontiguousarray(frame[::-1] if bottom_up else frame)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            if not self._closed:
                self._closed = True
                self._q.put(_STOP)
                self._thread.join()
            self.abort()


def poster_index(n: int, frac: float) -> int:
    return min(n - 1, max(0, round(frac * (n - 1))))


def encode_frames(
    frames: np.ndarray,
    out_path: str | os.PathLike[str],
    video: VideoConfig | None = None,
) -> ClipInfo:
    """Encode ready frames ``[H, h, w, 3]`` (top row first) to a clip plus poster."""
    video = video or VideoConfig()
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8 or len(arr) == 0:
        raise ValueError(f"frames must be non-empty uint8 [H, h, w, 3], got {arr.dtype} {arr.shape}")
    n, h, w, _ = arr.shape
    t0 = time.perf_counter()
    writer = VideoWriter(out_path, w, h, video, poster_index=poster_index(n, video.poster_frame))
    with writer:
        for f in arr:
            writer.write(f)
    return clip_info(writer, video, n, w, h, t0, render_s=0.0, backend=None, camera=None)


def clip_info(
    writer: VideoWriter,
    video: VideoConfig,
    n: int,
    w: int,
    h: int,
    t0: float,
    *,
    render_s: float,
    backend: str | None,
    camera: FittedCamera | None,
) -> ClipInfo:
    poster = writer.poster_path
    wall = time.perf_counter() - t0
    return ClipInfo(
        path=str(writer.path),
        poster_path=None if poster is None else str(poster),
        codec=writer.codec,
        container=_CONTAINER[writer.codec],
        pix_fmt="yuv420p",
        width=w,
        height=h,
        fps=video.fps,
        num_frames=n,
        duration_s=n / video.fps,
        bytes=writer.path.stat().st_size,
        backend=backend,
        camera=None if camera is None else asdict(camera),
        render_s=render_s,
        encode_s=writer.encode_s,
        wall_s=wall,
        pipeline_fps=n / wall if wall > 0 else 0.0,
    )


def probe_clip(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a clip back with PyAV: codec, pix_fmt, width, height, fps, decoded frame count, duration."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        codec = s.codec_context.name
        frames = sum(1 for _ in c.decode(s))
        rate = s.average_rate or s.base_rate
        dur = float(c.duration / av.time_base) if c.duration is not None else None
        return {
            "codec": codec,
            "format": c.format.name,
            "pix_fmt": s.codec_context.pix_fmt,
            "width": s.codec_context.width,
            "height": s.codec_context.height,
            "fps": float(rate) if rate else None,
            "frames": frames,
            "duration_s": dur,
        }
