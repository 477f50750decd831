"""The README's picture: ``predict.py`` on a shared real frame, its panel scaled down for the page.

    PYTHONPATH=src python scripts/readme_picture.py CKPT [--shared ../shared/data] [--width 1280]

Runs ``predict.py ckpt_path=CKPT`` on the ClearGrasp real-val D435 frame 80 with its ground truth
(rgb | raw depth | completed | ground truth | relative error, at the frame's native 1280x720) and
writes the panel, resized to ``--width`` pixels with area averaging, as
``docs/images/cleargrasp-d435-000000080_panel.png``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2

REPO = Path(__file__).resolve().parents[1]
FRAME = "000000080"
PICTURE = REPO / "docs" / "images" / f"cleargrasp-d435-{FRAME}_panel.png"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ckpt", type=Path, help="a checkpoint written by train.py")
    shared = Path(os.environ.get("HTMNET_SHARED_DATA", REPO.parent / "shared" / "data"))
    parser.add_argument("--shared", type=Path, default=shared, help="the shared sample data")
    parser.add_argument("--width", type=int, default=1280, help="the picture's width in pixels")
    args = parser.parse_args(argv)
    folder = args.shared / "cleargrasp-sample" / "real-val" / "d435"
    with tempfile.TemporaryDirectory() as out_dir:
        subprocess.run([sys.executable, "predict.py", f"ckpt_path={args.ckpt.resolve()}",
                        f"rgb={folder / f'{FRAME}-transparent-rgb-img.jpg'}",
                        f"depth={folder / f'{FRAME}-transparent-depth-img.exr'}",
                        f"gt={folder / f'{FRAME}-opaque-depth-img.exr'}", f"out_dir={out_dir}"],
                       cwd=REPO, check=True)
        panel = cv2.imread(str(Path(out_dir) / f"{FRAME}-transparent-rgb-img_panel.png"))
    height = round(panel.shape[0] * args.width / panel.shape[1])
    PICTURE.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(PICTURE), cv2.resize(panel, (args.width, height), interpolation=cv2.INTER_AREA),
                [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"written {PICTURE} ({args.width}x{height}, {PICTURE.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
