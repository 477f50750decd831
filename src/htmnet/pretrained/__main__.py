"""Pack a ``train.py`` checkpoint as weights-only safetensors + YAML: ``python -m htmnet.pretrained pack CKPT``.

    python -m htmnet.pretrained pack CKPT [--out FILE.safetensors] [--dtype float16|float32] [--replace]
                                          [--merge blend|select] [--image-size H W] [--shared DIR]

Writes ``FILE.safetensors`` and ``FILE.yaml`` (default: ``htmnet.safetensors`` in the package
folder, the model ``pretrained`` names; an existing one is kept unless ``--replace``).
``--merge`` stores the merge rule the packed model uses (``model.merge``, a network with a trust),
``--image-size`` the working size it runs at on frames (``inference.image_size``): the settings its
model card's figures were measured with, which a user's ``merge=`` / ``image_size=`` still override. When the
shared real frames are found (``--shared``, default ``$HTMNET_SHARED_DATA``) it completes them with
the checkpoint's own network and with the packed one and prints the largest difference of the
completed depth and both mean object-mask RMSEs: what packing in ``--dtype`` costs.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

from htmnet.core.errors import UserInputError
from htmnet.models.checkpoint import load_network, read_checkpoint
from htmnet.models.sensor_merge import MERGE_RULES, check_merge_rule
from htmnet.pretrained import MODEL_NAME, WEIGHTS_SUFFIX, load_packed, pretrained_dir, save_packed

DTYPES = {"float16": torch.float16, "float32": torch.float32}


def pack(ckpt: Path, out: Path, dtype: torch.dtype, replace: bool = False, merge: str | None = None,
         image_size: list[int] | None = None) -> tuple[Path, Path]:
    """Write checkpoint ``ckpt``'s network as ``out`` (+ ``.yaml``); returns the two files.

    ``merge``: the packed model's ``model.merge`` instead of the checkpoint's (a network with a
    trust only); ``image_size``: its ``inference.image_size``, the working size it runs at.
    """
    if out.exists() and not replace:
        raise UserInputError(f"{out} exists; pass --replace to replace it (ship a new model only when it is better)")
    stored = load_network(ckpt)
    config = stored.config
    if merge is not None:
        if not hasattr(stored.net, "merge"):
            raise UserInputError(f"--merge {merge}: {ckpt}'s network ({type(stored.net).__name__}) has no trust to "
                                 "merge by; leave --merge out")
        config = {**config, "model": {**config["model"], "merge": check_merge_rule(merge)}}
    if image_size is not None and (len(image_size) != 2 or min(image_size) < 1):
        raise UserInputError(f"--image-size must be H W in pixels, got {image_size}")
    checkpoint = read_checkpoint(ckpt)
    source = {"checkpoint": ckpt.name, "global_step": checkpoint.get("global_step"), "epoch": checkpoint.get("epoch")}
    inference = {"image_size": [int(side) for side in image_size]} if image_size is not None else None
    return save_packed(stored.net, config, stored.hyper_parameters, out, dtype=dtype, source=source,
                       inference=inference)


def packing_difference(ckpt: Path, packed: Path, shared: Path) -> dict[str, float]:
    """Complete the shared real frames with the checkpoint's network and with the packed one, the
    checkpoint's run with the packed model's merge rule and working size: the largest |difference|
    of the completed depth (m) and each one's mean object-mask RMSE (m)."""
    from htmnet.app.real_eval import evaluate_frames, mean_figures, shared_frames
    from htmnet.infer.completer import DepthCompleter

    frames = shared_frames(shared)
    if not frames:
        raise UserInputError(f"--shared {shared}: no shared real frames there")
    repacked = DepthCompleter.from_checkpoint(packed)
    original = DepthCompleter.from_checkpoint(ckpt, image_size=repacked.image_size, merge=repacked.merge)
    largest = max(float(np.abs(original.complete(rgb, raw) - repacked.complete(rgb, raw)).max())
                  for _, rgb, raw, _, _ in frames)
    return {"max_abs_diff_m": largest, "frames": len(frames),
            **{f"{name}_rmse_m": mean_figures(evaluate_frames(completer, frames))["model"]["rmse"]
               for name, completer in (("checkpoint", original), ("packed", repacked))}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m htmnet.pretrained", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    pack_parser = commands.add_parser("pack", help="a train.py checkpoint -> weights-only safetensors + YAML")
    pack_parser.add_argument("ckpt", type=Path)
    pack_parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"the .safetensors file (default: {MODEL_NAME}{WEIGHTS_SUFFIX} in the package folder)",
    )
    pack_parser.add_argument("--dtype", choices=sorted(DTYPES), default="float16")
    pack_parser.add_argument("--replace", action="store_true", help="replace an existing packed model")
    pack_parser.add_argument("--merge", choices=MERGE_RULES, help="the packed model's merge rule (model.merge)")
    pack_parser.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"),
                             help="the working size the packed model runs at on frames (inference.image_size)")
    pack_parser.add_argument(
        "--shared",
        type=Path,
        default=os.environ.get("HTMNET_SHARED_DATA"),
        help="the shared data folder whose real frames check the packed weights",
    )
    args = parser.parse_args(argv)
    out = args.out or pretrained_dir() / f"{MODEL_NAME}{WEIGHTS_SUFFIX}"
    try:
        written = pack(args.ckpt, out, DTYPES[args.dtype], replace=args.replace, merge=args.merge,
                       image_size=args.image_size)
        load_packed(out)  # it reads back
        print(
            f"packed {args.ckpt} ({args.dtype}) -> "
            + ", ".join(f"{p} ({p.stat().st_size / 2**20:.1f} MiB)" for p in written)
        )
        if args.shared is not None and Path(args.shared).is_dir():
            figures = packing_difference(args.ckpt, out, Path(args.shared))
            print(
                f"on the {figures['frames']} shared real frames: completed depth differs by at most "
                f"{1000 * figures['max_abs_diff_m']:.3f} mm; mean object-mask RMSE "
                f"{1000 * figures['checkpoint_rmse_m']:.3f} mm "
                f"(checkpoint) vs {1000 * figures['packed_rmse_m']:.3f} mm (packed)"
            )
    except (UserInputError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
