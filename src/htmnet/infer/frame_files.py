"""``predict.py`` on files: frames named by files, folders or globs, read, completed and written.

* :func:`pair_frame_files` turns ``rgb=``, ``depth=`` (``mask=``, ``gt=``) into the
  :class:`FrameFiles` of each frame, paired by frame number;
* :func:`read_frame` reads and checks one frame's files (through
  :meth:`htmnet.infer.completer.DepthCompleter.check_frame`, the errors naming the files);
* :func:`write_frame_outputs` writes the chosen :data:`FRAME_OUTPUTS` of a completed frame:
  ``<stem>_depth.png`` (uint16 mm), ``<stem>_depth.npy`` (float32 m; for a network with a trust
  also ``<stem>_trust.npy``, float32 ``t`` in [0, 1]: the probability that the reading is right,
  :class:`htmnet.infer.completer.Completion`), ``<stem>_trust.png`` (8-bit, ``255 * t``),
  ``<stem>_panel.png`` and, with intrinsics, ``<stem>.ply``, each appearing whole
  (:mod:`htmnet.core.files`); :func:`check_outputs` reads ``outputs=``;
* :func:`predict_files` is ``predict.py rgb=... depth=...``: everything checked first, then
  batch by batch.
"""
from __future__ import annotations

import dataclasses
import glob
import io
import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from htmnet.core.camera import parse_intrinsics
from htmnet.core.errors import USER_ERRORS, ArgumentError, UserInputError
from htmnet.core.files import atomic_write_bytes
from htmnet.core.png import png_bytes
from htmnet.core.pointcloud import depth_to_points, write_ply
from htmnet.core.visualize import depth_panel, trust_to_u8
from htmnet.data.io import read_depth_any, read_mask, read_rgb
from htmnet.infer.completer import DepthCompleter
from htmnet.infer.domain import DomainWatch

log = logging.getLogger("htmnet")

RGB_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".png", ".exr", ".npy")
MASK_SUFFIXES = (".png",)
PNG_DEPTH_SCALE = 1000.0
"""Units per metre of the ``<stem>_depth.png`` files predict writes (millimetres)."""
FRAME_OUTPUTS = ("depth", "npy", "trust", "panel", "ply")
"""The files ``predict.py outputs=[...]`` writes per frame: ``depth`` ``<stem>_depth.png`` (uint16
mm), ``npy`` ``<stem>_depth.npy`` (float32 m), ``trust`` ``<stem>_trust.png`` (uint8, 255 = the
reading fully trusted; for a network with a trust, :class:`htmnet.models.SensorMergeNet`),
``panel`` ``<stem>_panel.png`` (rgb | raw | completed ...), ``ply`` ``<stem>.ply`` (with intrinsics)."""


@dataclasses.dataclass(frozen=True)
class FrameFiles:
    """The files of one frame; ``stem`` (the RGB file's stem) names its outputs."""

    stem: str
    rgb: Path
    depth: Path
    mask: Path | None = None
    gt: Path | None = None


def _is_pattern(spec: str) -> bool:
    return any(char in spec for char in "*?[")


def _file_set(key: str, spec: str, suffixes: Sequence[str]) -> list[Path] | None:
    """The sorted files of a folder or glob ``spec`` with one of ``suffixes``; ``None`` for one file."""
    if _is_pattern(spec):
        files = [Path(p) for p in glob.glob(spec)]
    elif Path(spec).is_dir():
        files = list(Path(spec).iterdir())
    else:
        return None
    files = sorted(p for p in files if p.is_file() and p.suffix.lower() in suffixes)
    if not files:
        raise UserInputError(f"{key}={spec}: no {'/'.join(suffixes)} files there")
    return files


def frame_number(path: Path) -> int | None:
    """The frame number of a file name: the first run of digits in its stem (``000000080-...`` -> 80)."""
    match = re.search(r"\d+", path.stem)
    return None if match is None else int(match.group())


def _numbered(key: str, spec: str, files: Sequence[Path]) -> dict[int, Path]:
    by_number: dict[int, Path] = {}
    for path in files:
        number = frame_number(path)
        if number is None:
            raise UserInputError(f"{key}={spec}: {path.name} has no frame number (digits) in its name to pair it by")
        if number in by_number:
            raise UserInputError(
                f"{key}={spec}: frame {number} matches both {by_number[number].name} and {path.name}; "
                f"narrow it with a glob, e.g. {key}='FOLDER/*-transparent-rgb-img.jpg'"
            )
        by_number[number] = path
    return by_number


def pair_frame_files(rgb: str, depth: str, mask: str | None = None, gt: str | None = None) -> list[FrameFiles]:
    """The frames named by ``rgb=``, ``depth=`` (and ``mask=``, ``gt=``): files, folders or globs.

    One file each gives one frame. A folder or glob (``*``, ``?``, ``[``) gives every file in it
    with a matching extension (RGB .png/.jpg/.jpeg, depth and gt .png/.exr/.npy, mask .png);
    then all four must be folders or globs, and files are paired by frame number, the first
    run of digits in the name (``000000080-transparent-rgb-img.jpg`` and
    ``000000080-transparent-depth-img.exr`` are frame 80, so are ``rgb80.png`` and
    ``depth0080.npy``). Every RGB frame needs its depth (and mask / gt when given); files
    without an RGB frame are ignored.
    """
    specs = {
        "rgb": (rgb, RGB_SUFFIXES),
        "depth": (depth, DEPTH_SUFFIXES),
        "mask": (mask, MASK_SUFFIXES),
        "gt": (gt, DEPTH_SUFFIXES),
    }
    given = {key: (str(spec), suffixes) for key, (spec, suffixes) in specs.items() if spec is not None}
    sets = {key: _file_set(key, spec, suffixes) for key, (spec, suffixes) in given.items()}
    if sets["rgb"] is None:
        several = [key for key, files in sets.items() if files is not None]
        if several:
            raise UserInputError(
                f"rgb={rgb} is one file but {several[0]}={given[several[0]][0]} is a folder or glob; "
                "give one file each, or folders / globs for all of them"
            )
        paths = {key: Path(spec) for key, (spec, _) in given.items()}
        return [FrameFiles(stem=paths["rgb"].stem, **paths)]
    singles = [key for key, files in sets.items() if files is None]
    if singles:
        raise UserInputError(
            f"rgb={rgb} is a folder or glob but {singles[0]}={given[singles[0]][0]} is not one (or does not exist); "
            "give folders / globs for all of them, paired by frame number"
        )
    numbered = {key: _numbered(key, given[key][0], files) for key, files in sets.items()}
    frames = []
    for number, rgb_path in sorted(numbered["rgb"].items()):
        paths = {"rgb": rgb_path}
        for key in ("depth", "mask", "gt"):
            if key in numbered:
                if number not in numbered[key]:
                    raise UserInputError(f"{key}={given[key][0]}: no file for frame {number} ({rgb_path.name})")
                paths[key] = numbered[key][number]
        frames.append(FrameFiles(stem=rgb_path.stem, **paths))
    return frames


@dataclasses.dataclass(frozen=True)
class FrameData:
    """One frame read from disk and checked: ``rgb`` uint8, ``depth`` / ``gt`` float32 metres (0 = none)."""

    files: FrameFiles
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None
    gt: np.ndarray | None


def check_depth_scale(depth_scale: object) -> None:
    """Refuse a ``depth_scale`` (depth PNG units per metre) that is not a number > 0."""
    if isinstance(depth_scale, bool) or not isinstance(depth_scale, (int, float)) or not depth_scale > 0:
        raise ArgumentError(
            f"{{depth_scale}} must be > 0 (depth PNG units per metre, 1000 = millimetres), got {depth_scale!r}",
            "depth_scale",
        )


def read_frame(completer: DepthCompleter, files: FrameFiles, depth_scale: float) -> FrameData:
    """Read and check one frame's files (``depth_scale``: units per metre of a depth / gt PNG)."""
    rgb = read_rgb(files.rgb)
    depth = read_depth_any(files.depth, depth_scale)
    mask = None if files.mask is None else read_mask(files.mask)
    gt = None if files.gt is None else read_depth_any(files.gt, depth_scale)
    rgb, depth, mask = completer.check_frame(
        rgb, depth, mask, rgb_name=str(files.rgb), depth_name=str(files.depth), mask_name=str(files.mask)
    )
    if gt is not None:
        if gt.shape != depth.shape:
            raise UserInputError(
                f"{files.gt}: ground truth is {gt.shape[1]}x{gt.shape[0]} but the frame ({files.rgb}) is "
                f"{depth.shape[1]}x{depth.shape[0]}"
            )
        gt = np.where(np.isfinite(gt), gt, 0).astype(np.float32)
    return FrameData(files, rgb, depth, mask, gt)


def depth_to_png_mm(depth: np.ndarray) -> np.ndarray:
    """Metres -> uint16 millimetres (rounded; clipped to 0..65535, i.e. at most 65.5 m); one
    temporary, rounded and clipped in place."""
    millimetres = depth * PNG_DEPTH_SCALE
    np.round(millimetres, out=millimetres)
    np.clip(millimetres, 0, np.iinfo(np.uint16).max, out=millimetres)
    return millimetres.astype(np.uint16)


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array.astype(np.float32))
    return buffer.getvalue()


def check_outputs(outputs: Sequence[str] | None, allowed: Sequence[str], default: Sequence[str]) -> tuple[str, ...]:
    """``outputs=`` as a tuple of names from ``allowed`` (``None``: ``default``), or one line naming the unknown one."""
    if outputs is None:
        return tuple(default)
    if isinstance(outputs, str) or not all(isinstance(name, str) for name in outputs):
        raise ArgumentError(f"{{outputs}} must be a list of names from [{','.join(allowed)}], got {outputs!r}",
                            "outputs")
    unknown = [name for name in outputs if name not in allowed]
    if unknown:
        raise ArgumentError(
            f"{{outputs}}: {unknown[0]!r} is not an output here; choose from [{','.join(allowed)}]", "outputs"
        )
    return tuple(dict.fromkeys(outputs))


def write_frame_outputs(
    out_dir: Path,
    stem: str,
    rgb: np.ndarray,
    pred: np.ndarray,
    panel: np.ndarray | None,
    intrinsics: np.ndarray | None,
    trust: np.ndarray | None = None,
    outputs: Sequence[str] = FRAME_OUTPUTS,
) -> list[Path]:
    """Write the ``outputs`` (:data:`FRAME_OUTPUTS`) of a completed frame ``pred`` (metres); each
    under a temporary name, then moved into place. ``trust`` (in [0, 1]) is written where given
    (``trust``: its 8-bit PNG, ``npy``: beside the depth as float32), ``ply``
    (coloured by ``rgb``) with ``intrinsics``; ``panel``, the RGB picture, is needed with ``panel``."""
    written = []
    if "depth" in outputs:
        written.append(atomic_write_bytes(out_dir / f"{stem}_depth.png", png_bytes(depth_to_png_mm(pred))))
    if "npy" in outputs:
        written.append(atomic_write_bytes(out_dir / f"{stem}_depth.npy", _npy_bytes(pred)))
        if trust is not None:
            written.append(atomic_write_bytes(out_dir / f"{stem}_trust.npy", _npy_bytes(trust)))
    if "trust" in outputs and trust is not None:
        written.append(atomic_write_bytes(out_dir / f"{stem}_trust.png", png_bytes(trust_to_u8(trust))))
    if "panel" in outputs:
        written.append(
            atomic_write_bytes(out_dir / f"{stem}_panel.png", png_bytes(panel))
        )
    if "ply" in outputs and intrinsics is not None:
        points, colors = depth_to_points(pred, intrinsics, rgb)
        written.append(write_ply(out_dir / f"{stem}.ply", points, colors))
    return written


def predict_files(
    ckpt_path: str | None,
    rgb: str | None,
    depth: str | None,
    out_dir: str,
    mask: str | None = None,
    gt: str | None = None,
    depth_scale: float = 1000.0,
    intrinsics: str | Sequence[float] | None = None,
    intrinsics_size: Sequence[int] | None = None,
    image_size: Sequence[int] | None = None,
    device: str = "cpu",
    batch_size: int = 1,
    keep_valid: bool = False,
    skip_bad: bool = False,
    outputs: Sequence[str] | None = None,
    backend: str = "torch",
    merge: str | None = None,
) -> dict[str, int]:
    """``predict.py``: complete every frame named by ``rgb``/``depth`` and write its outputs to ``out_dir``.

    Everything is checked first — the settings, the checkpoint, every frame's files and, with
    intrinsics, their fit to every frame — so that a bad input stops the run before anything is
    written; frames unlike the training data are warned about then (:class:`DomainWatch`); with
    ``skip_bad`` a bad frame is reported (one warning line naming its file) and left out instead,
    and only a folder without one good frame stops the run. Frames are read, completed and
    written ``batch_size`` at a time, so memory does not grow with their number. See
    :func:`pair_frame_files` for folders / globs, :meth:`DepthCompleter.complete_batch` for
    ``keep_valid`` and :func:`write_frame_outputs` for the files (``outputs``: which of
    :data:`FRAME_OUTPUTS`, ``None`` = all; ``backend``, ``merge``: see :meth:`DepthCompleter.from_checkpoint`).
    Returns ``{"frames": written, "skipped": bad frames left out}``.
    """
    for key, value in (("ckpt_path", ckpt_path), ("rgb", rgb), ("depth", depth)):
        if value is None:
            raise UserInputError(
                f"{key}= is required: python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [out_dir=DIR]"
            )
    check_depth_scale(depth_scale)
    outputs = check_outputs(outputs, FRAME_OUTPUTS, FRAME_OUTPUTS)
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise UserInputError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    camera = None if intrinsics is None else parse_intrinsics(intrinsics, intrinsics_size)
    frames = pair_frame_files(rgb, depth, mask, gt)
    stems = [frame.stem for frame in frames]
    if len(set(stems)) != len(stems):
        duplicate = next(stem for stem in stems if stems.count(stem) > 1)
        raise UserInputError(f"rgb={rgb}: two frames are named {duplicate!r}; their outputs would overwrite each other")
    completer = DepthCompleter.from_checkpoint(ckpt_path, device=device, image_size=image_size, backend=backend,
                                                 merge=merge)
    watch = DomainWatch(completer.domain)
    good = []
    for files in frames:
        try:
            frame = read_frame(completer, files, depth_scale)
            if camera is not None:
                camera.for_size(frame.depth.shape)
        except USER_ERRORS as error:
            if not skip_bad:
                raise
            log.warning("skipped frame %s: %s", files.stem, error)
            continue
        watch.check(frame.depth, str(files.depth))
        good.append(files)
    if not good:
        raise UserInputError(f"rgb={rgb}: none of the {len(frames)} frame(s) could be read (see the warnings above)")
    skipped, frames = len(frames) - len(good), good

    from rich.progress import Progress

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with Progress(transient=True) as progress:
        task = progress.add_task("completing depth", total=len(frames))
        for start in range(0, len(frames), int(batch_size)):
            batch = [read_frame(completer, files, depth_scale) for files in frames[start : start + int(batch_size)]]
            masks = None if batch[0].mask is None else [f.mask for f in batch]
            done = completer.complete_batch(
                [f.rgb for f in batch], [f.depth for f in batch], masks, keep_valid, return_trust=True
            )
            for frame, completion in zip(batch, done):
                matrix = None if camera is None else camera.for_size(completion.depth.shape)
                panel = (
                    None
                    if "panel" not in outputs
                    else depth_panel(frame.rgb, frame.depth, completion.depth, frame.gt, trust=completion.trust)
                )
                write_frame_outputs(
                    out, frame.files.stem, frame.rgb, completion.depth, panel, matrix, completion.trust, outputs
                )
            progress.advance(task, len(batch))
    log.info(
        "completed %d frame(s) at %dx%d%s; outputs in %s",
        len(frames),
        *completer.image_size[::-1],
        f", skipped {skipped} bad one(s)" if skipped else "",
        out,
    )
    return {"frames": len(frames), "skipped": skipped}
