"""eval/model_card.py: the code row names a commit only where the sources prove it."""

import importlib.util
from pathlib import Path

SPEC = importlib.util.spec_from_file_location(
    "model_card", Path(__file__).resolve().parents[1] / "eval" / "model_card.py")
model_card = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(model_card)

HERE = {"commit": "b820f25b756866788333b1973dd4c669fb08ee2b", "dirty": False, "source_sha256": "ab" * 32}


def test_stale_git_metadata_with_these_sources_names_this_commit():
    row = model_card._code_row({"commit": "ef7f797", "dirty": True, "source_sha256": "ab" * 32}, HERE)
    assert "commit ef7f797 (with local changes)" in row and "the package sources of commit b820f25" in row


def test_other_sources_or_a_dirty_checkout_name_no_commit():
    other = {"commit": "ef7f797", "dirty": True, "source_sha256": "cd" * 32}
    assert "package sources of" not in model_card._code_row(other, HERE)
    same = dict(other, source_sha256="ab" * 32)
    assert "package sources of" not in model_card._code_row(same, dict(HERE, dirty=True))
    clean = {"commit": "ef7f797", "dirty": False, "source_sha256": "ab" * 32}  # its own commit says it
    assert "package sources of" not in model_card._code_row(clean, HERE)
