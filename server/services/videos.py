"""Probing an uploaded clip with PyAV before it is stored.

Cheap by design: the container header, one pass over the video stream's packets (demuxed, not
decoded) and one decoded frame. PyAV is FFmpeg's binding; it brings neither torch nor MuJoCo into
the API process.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import av

from server.services.errors import Invalid

DEFAULT_FPS = 30.0
"""The playback rate of an upload that states none: the renderer's (``sim.video.VideoConfig``),
one frame per control step."""

PLAYABLE_CODECS = frozenset({"h264", "vp8", "vp9", "av1"})
"""Codecs the labeling page's browsers play in MP4 or WebM."""

CONTAINER_OF_SUFFIX = {".mp4": "mp4", ".webm": "webm"}
"""The name FFmpeg lists for the container the file's header announced (its demuxer names are
``mov,mp4,m4a,3gp,3g2,mj2`` and ``matroska,webm``)."""

MAX_SIDE = 4096
"""Largest width or height accepted; decoding the probe frame of a larger clip costs too much."""

FRAME_TOLERANCE = 1
"""A clip may have one frame more or fewer than the arrays have steps (encoders differ on the
last frame), and last that much longer or shorter."""

DURATION_SLACK_S = 0.005
"""Rounding of stored timestamps (Matroska keeps milliseconds)."""


@dataclass(frozen=True)
class ProbedVideo:
    codec: str
    width: int
    height: int
    frames: int
    duration_s: float


def probe_video(data: bytes, suffix: str, length: int, fps: float) -> ProbedVideo:
    """Open ``data`` (an ``.mp4`` or ``.webm`` by its header) with PyAV and check that it has one
    video stream in a playable codec that decodes, whose frame count and duration fit ``length``
    steps shown at ``fps``; raise Invalid naming ``video`` otherwise."""
    try:
        return _probe(data, suffix, length, fps)
    except Invalid:
        raise
    except Exception as exc:  # noqa: BLE001  (hostile bytes make FFmpeg fail in many ways; each is a refusal)
        raise Invalid(
            f"video: not a readable {suffix[1:].upper()} clip ({exc.__class__.__name__}: {str(exc)[:120]})"
        ) from None


def _probe(data: bytes, suffix: str, length: int, fps: float) -> ProbedVideo:
    with av.open(io.BytesIO(data), mode="r") as container:
        formats = container.format.name.split(",")
        if CONTAINER_OF_SUFFIX[suffix] not in formats:
            raise Invalid(
                f"video: the header says {suffix[1:].upper()}, but FFmpeg reads {container.format.name}"
            )
        streams = container.streams.video
        if len(streams) != 1:
            raise Invalid(f"video: has {len(streams)} video streams, needs exactly one")
        stream = streams[0]
        context = stream.codec_context
        if context.name not in PLAYABLE_CODECS:
            raise Invalid(f"video: codec {context.name} is not one of {', '.join(sorted(PLAYABLE_CODECS))}")
        codec, width, height = context.name, context.width, context.height
        if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
            raise Invalid(f"video: {width}x{height} is outside 1 .. {MAX_SIDE} per side")
        if stream.time_base is None:
            raise Invalid("video: its stream has no time base")
        context.thread_count = 1  # one probe frame: threads would cost more than they save

        frames, first_pts, last_end, decoded = 0, 0, 0, False
        for packet in container.demux(stream):
            if packet.pts is None:  # the demuxer's empty packet at the end of the stream
                continue
            end = packet.pts + (packet.duration or 0)
            first_pts = packet.pts if frames == 0 else min(first_pts, packet.pts)
            last_end = end if frames == 0 else max(last_end, end)
            frames += 1
            if not decoded:
                decoded = bool(packet.decode())
        if frames and not decoded:
            decoded = bool(context.decode(None))  # frames a decoder holds back until flushed
        if not decoded:
            raise Invalid("video: no frame of it could be decoded")
        span_s = float((last_end - first_pts) * stream.time_base)
        declared_s = float(container.duration / av.time_base) if container.duration else None

    expected_s = length / fps
    if abs(frames - length) > FRAME_TOLERANCE:
        raise Invalid(
            f"video: has {frames} frames, but the arrays have H = {length} steps, one frame each "
            f"(+-{FRAME_TOLERANCE})"
        )
    slack_s = FRAME_TOLERANCE / fps + DURATION_SLACK_S
    for what, seconds in (("its frames span", span_s), ("its container says", declared_s)):
        if seconds is not None and abs(seconds - expected_s) > slack_s:
            raise Invalid(
                f"video: {what} {seconds:.3f} s, but H = {length} steps at {fps:g} fps last "
                f"{expected_s:.3f} s (+-1 frame)"
            )
    return ProbedVideo(codec, width, height, frames, span_s)
