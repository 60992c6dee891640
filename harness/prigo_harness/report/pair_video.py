"""One MP4 per pair: the unguided arm left, the guided arm right, the same camera, and
under each a strip of the episode's primitives.

Each panel is the arm's camera frame with a title (the arm, and its outcome once it
ended), then the strip: one column per env step on a time axis shared by both panels,
coloured by class (:func:`class_colour`: one colour per class name, the same in every
taxonomy), a row for the executed hard label (full taxonomy) and, for a guided arm, a
row per target (PANet's argmax; for the oracle arm the oracle's class and PANet's), a
white cursor at the current step and a tick where the arm ended. From the frame where an
arm succeeded (green) or failed (red; chains: amber for a partial chain) its panel is
framed in that colour and holds its last frame (the video holds the end for a second). A legend of the classes closes the video.

Frames are composed with numpy on strips drawn once per pair; the encoder is
imageio-ffmpeg's own ffmpeg (libx264, yuv420p, faststart: plays in browsers).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np

from .. import _core
from ..errors import ConfigError
from ..vocabulary import CHAIN_LENGTH, CLASS_NAMES, FIXED_TARGET_ARMS, TAXONOMIES, arm_label
from .frames import FRAME_SIZE

FPS = 20  # the envs' control frequency: the video runs in real time
HOLD = FPS  # frames the outcome stays on screen after the longer arm ended
TITLE_H = 20
ROW_H = 11
GUTTER = 52  # the strip rows' names
LEGEND_H = 32
GREEN, RED, AMBER = (40, 170, 60), (210, 40, 40), (230, 160, 20)

#: tab10's colours (and two more), given in order to the class names of every taxonomy:
#: a class keeps its colour in every video and every taxonomy.
_COLOURS = [(150, 150, 150), (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
            (140, 86, 75), (227, 119, 194), (23, 190, 207), (188, 189, 34), (255, 187, 120), (152, 223, 138)]
ALL_CLASSES = tuple(dict.fromkeys(n for t in TAXONOMIES for n in _core.class_names(t)))


def class_colour(name: str) -> Tuple[int, int, int]:
    if name not in ALL_CLASSES:
        return (90, 90, 90)
    return _COLOURS[ALL_CLASSES.index(name) % len(_COLOURS)]


@dataclass
class Arm:
    """What one panel shows: the arm's frames (a :class:`~.frames.FrameTap` or anything
    with ``frame(i)`` and ``count``) and its (replayed) record."""

    frames: Any
    record: Dict[str, Any]

    @property
    def label(self) -> str:
        return arm_label(self.record["arm"], self.record["taxonomy"])

    @property
    def steps(self) -> int:
        return max(0, self.frames.count - 1)

    def outcome(self) -> Tuple[str, Tuple[int, int, int]]:
        r = self.record
        if r.get("error"):
            return f"error: {r['error'].get('type', '?')}", RED
        if "completed" in r:
            c = int(r["completed"])
            return f"{c}/{CHAIN_LENGTH} subtasks", GREEN if c == CHAIN_LENGTH else AMBER if c else RED
        if r.get("success"):
            return f"success at step {self.steps}", GREEN
        return f"failed ({self.steps} steps)", RED

    def rows(self) -> List[Tuple[str, List[int], Sequence[str]]]:
        """(row name, class ids per step, the ids' class names)."""
        t = self.record.get("timeline") or {}
        targets = _core.class_names(self.record.get("taxonomy", "full"))
        out = [("executed", list(t.get("labels", [])), CLASS_NAMES)]
        if self.record["arm"] in FIXED_TARGET_ARMS:  # the class it was guided toward
            arm = self.record["arm"]
            out.append((arm, list(t.get(arm) or []), targets))
        if self.record["arm"] != "nopg":
            out.append(("PANet", list(t.get("panet", [])), targets))
        return out


def _font(size: int) -> Any:
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


def _text_image(text: str, width: int, height: int, colour: Tuple[int, int, int], size: int = 12) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, height), (20, 20, 20))
    ImageDraw.Draw(img).text((4, (height - size) // 2 - 1), text, fill=colour, font=_font(size))
    return np.asarray(img)


class Panel:
    """One arm's column: title variants, strip and border, composed per frame."""

    def __init__(self, arm: Arm, horizon: int, n_rows: int) -> None:
        self.arm = arm
        self.horizon = max(1, horizon)
        self.end = arm.steps
        text, self.colour = arm.outcome()
        self.title_running = _text_image(arm.label, FRAME_SIZE, TITLE_H, (235, 235, 235))
        self.title_done = _text_image(f"{arm.label}: {text}", FRAME_SIZE, TITLE_H, self.colour)
        self.strip = self._strip(n_rows)

    def x(self, step: int) -> int:
        return GUTTER + int(round(step * (FRAME_SIZE - GUTTER - 3) / self.horizon))

    def _strip(self, n_rows: int) -> np.ndarray:
        from PIL import Image, ImageDraw

        h = n_rows * (ROW_H + 2) + 4
        img = Image.new("RGB", (FRAME_SIZE, h), (20, 20, 20))
        d = ImageDraw.Draw(img)
        for r, (name, ids, names) in enumerate(self.arm.rows()):
            y0 = 2 + r * (ROW_H + 2)
            d.text((3, y0), name, fill=(200, 200, 200), font=_font(9))
            for i, c in enumerate(ids):
                label = names[c] if 0 <= c < len(names) else "?"
                d.rectangle([self.x(i), y0, max(self.x(i), self.x(i + 1) - 1), y0 + ROW_H - 1], fill=class_colour(label))
        xe = self.x(self.end)
        d.rectangle([xe, 0, min(FRAME_SIZE - 1, xe + 2), h - 1], fill=self.colour)
        return np.asarray(img)

    def compose(self, j: int) -> np.ndarray:
        frame = self.arm.frames.frame(j).copy()
        done = j >= self.end
        if done:  # the arm has ended: frame its last image in the outcome's colour
            b = 4
            frame[:b], frame[-b:], frame[:, :b], frame[:, -b:] = self.colour, self.colour, self.colour, self.colour
        strip = self.strip.copy()
        xc = self.x(min(j, self.end))
        strip[:, xc: xc + 1] = 255
        return np.concatenate([self.title_done if done else self.title_running, frame, strip], axis=0)


def _legend(width: int, arms: Sequence[Arm]) -> np.ndarray:
    """The classes of the full taxonomy, and those of an ablated one that a panel shows."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, LEGEND_H), (20, 20, 20))
    d = ImageDraw.Draw(img)
    shown = {n for a in arms for _, _, names in a.rows() for n in names}
    names = [n for n in ALL_CLASSES if n in CLASS_NAMES or n in shown]
    x, y = 4, 3
    for n in names:
        w = 16 + int(d.textlength(n, font=_font(10)))
        if x + w > width:
            x, y = 4, y + 14
        d.rectangle([x, y + 2, x + 9, y + 11], fill=class_colour(n))
        d.text((x + 12, y), n, fill=(220, 220, 220), font=_font(10))
        x += w + 8
    return np.asarray(img)


def _pad16(img: np.ndarray) -> np.ndarray:
    """H.264 in yuv420p wants sides divisible by 16 (else ffmpeg rescales)."""
    h, w = img.shape[:2]
    out = np.full((-(-h // 16) * 16, -(-w // 16) * 16, 3), 20, dtype=np.uint8)
    out[:h, :w] = img
    return out


def write_pair_video(path: Path, arms: Sequence[Arm]) -> Dict[str, Any]:
    """Writes ``arms`` (one or two, left to right) as an MP4 at ``path``; returns
    ``{"frames": n, "size": [w, h]}``."""
    import imageio_ffmpeg

    if not 1 <= len(arms) <= 2:
        raise ConfigError(f"a pair video shows one or two arms, got {len(arms)}")
    horizon = max(a.steps for a in arms)
    n_rows = max(len(a.rows()) for a in arms)
    panels = [Panel(a, horizon, n_rows) for a in arms]
    legend = _legend(FRAME_SIZE * len(arms), arms)
    first = _pad16(np.concatenate([np.concatenate([p.compose(0) for p in panels], axis=1), legend], axis=0))
    size = (first.shape[1], first.shape[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    writer = imageio_ffmpeg.write_frames(
        str(tmp), size, fps=FPS, codec="libx264", quality=None, macro_block_size=16, ffmpeg_log_level="error",
        output_params=["-crf", "28", "-preset", "veryfast", "-movflags", "+faststart"],
    )
    writer.send(None)  # starts ffmpeg
    try:
        writer.send(first)
        for j in range(1, horizon + 1 + HOLD):
            writer.send(_pad16(np.concatenate([np.concatenate([p.compose(j) for p in panels], axis=1), legend], axis=0)))
    finally:
        writer.close()
    tmp.replace(path)
    return {"frames": horizon + 1 + HOLD, "size": list(size)}


def video_name(keys: Sequence[Any]) -> str:
    """The file name of a pair's video, from its episode keys' slugs (left to right)."""
    if len(keys) == 1:
        return f"{keys[0].slug()}.mp4"
    guided = keys[-1]
    return f"{guided.slug()}--vs-nopg.mp4"

