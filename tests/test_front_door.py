"""The light front door: using a trained model loads neither Lightning nor the training workshop.

``htmnet.load(ckpt).complete(rgb, depth)``, ``predict.py`` and ``export.py`` run in a fresh
interpreter here, for real, and then list the modules they loaded: none of Lightning, the training
layer (``htmnet.train``), the sweeps (``htmnet.sweeps``) or the scene generator
(``htmnet.data.synthetic``) may be among them.
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import REPO_ROOT, subprocess_env

FORBIDDEN = ("lightning", "pytorch_lightning", "htmnet.train", "htmnet.sweeps", "htmnet.data.synthetic")
"""What inference must not import (a module, or any module below it)."""

LIST_FORBIDDEN = textwrap.dedent(f"""
    def forbidden_modules():
        import sys
        return sorted(name for name in sys.modules
                      if any(name == root or name.startswith(root + ".") for root in {FORBIDDEN!r}))
""")


def _run(script: str) -> list[str]:
    """Run ``script`` in a fresh interpreter at the checkout's root; its stdout's lines."""
    env = subprocess_env(PYTHONPATH=str(REPO_ROOT / "src"), PYTHONWARNINGS="ignore")
    result = subprocess.run([sys.executable, "-c", LIST_FORBIDDEN + textwrap.dedent(script)], cwd=REPO_ROOT, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout.strip().splitlines()


@pytest.mark.slow
def test_a_completion_through_htmnet_load_and_the_export_script_import_no_training_code(smoke_checkpoint: Path):
    # a real completion; then export.py's module and everything it imports (the export itself
    # runs in tests/test_export.py)
    lines = _run(f"""
        import runpy
        import numpy as np
        import htmnet
        depth = np.full((48, 64), 0.8, np.float32)
        depth[10:20, 10:30] = 0
        completed = htmnet.load({str(smoke_checkpoint)!r}).complete(np.full((48, 64, 3), 128, np.uint8), depth)
        print(completed.shape, float(completed[15, 20]) > 0)
        print(forbidden_modules())
        runpy.run_path("export.py", run_name="export")
        import htmnet.infer.onnx_export
        print(forbidden_modules())
    """)
    assert lines == ["(48, 64) True", "[]", "[]"]


@pytest.mark.slow
def test_a_predict_run_imports_no_training_code(smoke_checkpoint: Path, frame80: dict[str, Path], tmp_path: Path):
    lines = _run(f"""
        import runpy, sys
        sys.argv = ["predict.py", "ckpt_path={smoke_checkpoint}", "rgb={frame80['rgb']}", "depth={frame80['depth']}",
                    "out_dir={tmp_path}"]
        runpy.run_path("predict.py", run_name="__main__")
        print(forbidden_modules())
    """)
    assert lines[-1] == "[]"
    completed = np.load(tmp_path / "000000080-transparent-rgb-img_depth.npy")
    assert completed.shape == (720, 1280) and np.isfinite(completed).all() and (completed > 0).mean() > 0.9
