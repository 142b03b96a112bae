"""docs/python-api.md: its python code blocks run as written (one realisation, a tiny
sweep to a temporary file, read, analysed, one figure on an Axes) and the API it shows
is what fraglab.engine exports."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "python-api.md"


def code_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_doc_has_a_python_example():
    blocks = code_blocks(DOC.read_text(encoding="utf-8"))
    assert blocks and all(b.strip() for b in blocks)
    assert "run_realisation" in blocks[0] and "run_sweep" in blocks[0] and "draw_" in blocks[0]


def test_import_is_cheap_and_exports_the_api():
    """Importing fraglab.engine loads neither numba, h5py nor matplotlib; the lazy names resolve."""
    code = (
        "import sys, fraglab.engine as fe\n"
        "heavy = [m for m in ('numba', 'h5py', 'matplotlib', 'scipy') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "for name in fe.__all__: getattr(fe, name)\n"
        "assert fe.draw_massdist is fe.plots.massdist and fe.draw_collapse is fe.plots.collapse\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_doc_example_runs_as_a_script(tmp_path):
    """The example, saved as a file and run with `python example.py` as a user would paste it:
    the sweep's spawned workers import that file, so this checks the guard as well as the
    API (issue 23, item 3: in-process exec() cannot see a missing guard)."""
    pytest.importorskip("fraglab.engine.run.realisation")
    blocks = code_blocks(DOC.read_text(encoding="utf-8"))
    script = tmp_path / "example.py"
    script.write_text(blocks[0], encoding="utf-8")
    env = {**os.environ, "TMPDIR": str(tmp_path)}  # the example's mkdtemp lands here
    run = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    out = run.stdout
    assert "particles," in out and "H = 3, v0 = 0.5: 2 realisations" in out and "v_c at H = 3:" in out
    assert list(tmp_path.glob("*/tiny.h5")) and list(tmp_path.glob("*/moments.png"))
