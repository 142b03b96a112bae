"""The module-size limit of `make lint` (scripts/check_module_size.py) finds what it looks for."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("check_module_size", ROOT / "scripts" / "check_module_size.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def test_a_module_over_the_limit_is_found_and_one_at_it_is_not(tmp_path):
    for package in check.PACKAGES:
        (tmp_path / package / "sub").mkdir(parents=True)
    (tmp_path / "engine" / "sub" / "long.py").write_text("x = 1\n" * (check.MAX_LINES + 1))
    (tmp_path / "service" / "at_limit.py").write_text("x = 1\n" * check.MAX_LINES)
    (tmp_path / "docs.txt").write_text("x\n" * 10_000)  # not a module of a package
    assert check.oversized(tmp_path) == [("engine/sub/long.py", check.MAX_LINES + 1)]
