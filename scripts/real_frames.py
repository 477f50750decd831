"""A checkpoint on every shared real frame, at native resolution: the README's real-frame table.

    PYTHONPATH=src python scripts/real_frames.py CKPT [CKPT ...] [--shared ../shared/data] [--merge blend|select]
                                                 [--image-size H W] [--split] [--plastic]
                                                 [--far-wall D [D ...]]

Scores the ClearGrasp real-val D435 frames (through the ClearGrasp loader, as
``eval.py data=cleargrasp ... native=true`` does) and the ClearPose L515 frame (read without the
``metadata.mat`` the sample lacks) with :mod:`htmnet.app.real_eval`: raw / inpaint / model rows per
frame and their means (with ``--split``, for a network with a trust, also the ``completion`` alone
and ``best select``, per pixel the reading or the completion, whichever is nearer the ground truth:
the output of a perfect trust, which tells whether a frame's error comes from the trust or the
completion), with the kept-reading figures (the valid readings off the objects: RMSE
against the ground truth, RMSE against the reading, share within 1 cm of it). For a network
that blends the reading back by a trust (the default
``model=sensor_merge``) it prints the mean trust ``t`` at native resolution on each frame's object
readings that are wrong and right (beyond / within the default ``loss.trust_tolerance`` of the ground truth,
:func:`htmnet.train.losses.trust_target`) and on its readings off the objects; for one with an object gate
(``model.object_gate``) the mean object probability ``p`` on and off each frame's object mask and the share
of those pixels where ``p > 0.5``. For the camera
frames without ground truth it prints how much the completion changes the valid readings. With
``--plastic``, a second table scores the D435 frames with their object readings redrawn as a
stereo camera reads mildly transparent plastic (:func:`htmnet.app.real_eval.plastic_frames`: 0.5-3 cm
behind the surface, with holes on up to 12-60% of each object), a stand-in for frames no shared sample has, with
a ``holes filled`` row: the readings kept as they are and only their holes inpainted. With
``--far-wall D``, a table per distance scores every frame with a wall ``D`` metres away in place of
what lies above its objects (:func:`htmnet.app.real_eval.far_wall_frames`).

With several checkpoints (the seeds of one recipe, or the runs of two, seed by seed) it prints one table
comparing them instead (:func:`htmnet.app.real_eval.format_runs_table`): per checkpoint the mean and
per-frame object figures, the least share of readings kept and whether every frame meets the kept bar,
then their mean and range. The seed of a 160-step fine-tune moves the L515 frame's MAE by up to 4 mm
(docs/real-frames-round3.md, section 23), so a change of recipe is judged over seeds.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from htmnet.app.real_eval import (
    KEPT_TOLERANCE_M,
    evaluate_frames,
    far_wall_frames,
    format_runs_table,
    format_table,
    plastic_frames,
    shared_frames,
)
from htmnet.app.trust_calibration import frame_trust
from htmnet.data.io import read_depth_png, read_rgb
from htmnet.infer.completer import DepthCompleter
from htmnet.train.losses import DepthCompletionLoss

REPO = Path(__file__).resolve().parents[1]


def trust_line(completer: DepthCompleter, tolerance: float, name: str, rgb, raw, gt, mask) -> str | None:
    """The mean trust on the frame's wrong and right object readings and on those off the
    objects; None for a network without a trust."""
    judged_trust = frame_trust(completer, tolerance, rgb, raw, gt)
    if judged_trust is None:
        return None
    trust, right, judged = judged_trust
    groups = {"object readings wrong": judged & mask & ~right, "right": judged & mask & right,
              "off the objects": judged & ~mask}
    return f"{name}: trust t on the " + ", ".join(
        f"{label} {trust[pixels].mean():.3f} ({pixels.sum()} px)" if pixels.any() else f"{label} -"
        for label, pixels in groups.items())


def object_line(completer: DepthCompleter, name: str, rgb, raw, mask) -> str | None:
    """The object head's mean probability ``p`` on and off the frame's object mask (resized to the
    native size, as the trust is) and the share above 0.5; None for a network without an object gate."""
    if getattr(completer.net, "object_head", None) is None:
        return None
    checked_rgb, checked_depth, _ = completer.check_frame(rgb, raw)
    rgb_t, depth_t, _ = completer.network_inputs([checked_rgb], [checked_depth])
    with torch.inference_mode():
        probability = torch.sigmoid(completer.net.heads(rgb_t, depth_t).object_logit)[0, 0].float().cpu().numpy()
    height, width = raw.shape
    p = cv2.resize(probability, (width, height), interpolation=cv2.INTER_LINEAR)
    return f"{name}: object probability p " + ", ".join(
        f"{label} {p[pixels].mean():.3f} ({np.mean(p[pixels] > 0.5):.1%} > 0.5)"
        for label, pixels in {"on the objects": mask, "off": ~mask}.items())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("ckpt", nargs="+",
                        help="a .ckpt, a packed model's .safetensors, or pretrained; several: one table comparing them")
    parser.add_argument("--shared", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--merge", choices=["blend", "select"], help="instead of the checkpoint's model.merge")
    parser.add_argument("--image-size", type=int, nargs=2, metavar=("H", "W"),
                        help="the working size to run at instead of the checkpoint's")
    parser.add_argument("--split", action="store_true",
                        help="add the rows of the completion alone and of a perfect trust (best select)")
    parser.add_argument("--plastic", action="store_true",
                        help="also score the D435 frames, their object readings redrawn as mildly transparent plastic")
    parser.add_argument("--far-wall", type=float, nargs="+", metavar="D", default=[],
                        help="also score every frame with a wall D metres away above its objects")
    args = parser.parse_args(argv)
    if len(args.ckpt) > 1 and (args.split or args.plastic or args.far_wall):
        parser.error("--split, --plastic and --far-wall score one checkpoint; give one, or leave them out "
                     "to compare several")
    frames = shared_frames(args.shared)
    if len(args.ckpt) > 1:
        records = {ckpt: evaluate_frames(DepthCompleter.from_checkpoint(ckpt, merge=args.merge,
                                                                        image_size=args.image_size), frames)
                   for ckpt in args.ckpt}
        print(format_runs_table(records))
        return 0
    completer = DepthCompleter.from_checkpoint(args.ckpt[0], merge=args.merge, image_size=args.image_size)
    print(format_table(evaluate_frames(completer, frames, split=args.split)))
    if args.plastic:
        print("\nThe D435 frames, their object readings redrawn as a stereo camera reads mildly transparent plastic:")
        print(format_table(evaluate_frames(completer, plastic_frames(frames), split=args.split, holes_filled=True)))
    for distance in args.far_wall:
        print(f"\nEvery frame with a wall {distance:g} m away in place of what lies above its objects:")
        print(format_table(evaluate_frames(completer, far_wall_frames(frames, distance), split=args.split)))
    tolerance = DepthCompletionLoss().trust_tolerance
    for name, rgb, raw, gt, mask in frames:
        for line in (trust_line(completer, tolerance, name, rgb, raw, gt, mask.astype(bool)),
                     object_line(completer, name, rgb, raw, mask.astype(bool))):
            if line is not None:
                print(line)
    camera = args.shared / "camera-frames"
    for folder in sorted(p for p in camera.iterdir() if (p / "raw_depth.png").is_file()) if camera.is_dir() else []:
        raw = read_depth_png(folder / "raw_depth.png", 1000.0)
        out = completer.complete(read_rgb(next(folder.glob("rgb.*"))), raw)
        read = raw > 0
        change = 1000 * np.abs(out[read] - raw[read])
        print(f"{folder.name}: valid readings ({read.mean():.1%} of the pixels, {raw[read].min():.2f}-"
              f"{raw[read].max():.2f} m) changed by median {np.median(change):.1f} mm, 95th percentile "
              f"{np.percentile(change, 95):.1f} mm, {np.mean(change <= 1000 * KEPT_TOLERANCE_M):.1%} within "
              f"1 cm; completion {out.min():.2f}-{out.max():.2f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
