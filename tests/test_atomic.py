import json
import os
import stat

import pytest

from mjx_isli.atomic import atomic_write, write_json


def test_write_json_round_trips_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "sub" / "summary.json"
    write_json(str(path), {"accuracy": 0.5})
    assert json.loads(path.read_text()) == {"accuracy": 0.5}
    assert os.listdir(path.parent) == ["summary.json"]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(str(path), {"old": 1})

    def broken(f):
        f.write('{"new": ')
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError, match="interrupted"):
        atomic_write(str(path), broken)
    assert json.loads(path.read_text()) == {"old": 1}
    assert os.listdir(tmp_path) == ["summary.json"]


def test_binary_file_gets_the_mode_open_would_give(tmp_path):
    path = tmp_path / "a.bin"
    atomic_write(str(path), lambda f: f.write(b"\x00\x01"), binary=True)
    assert path.read_bytes() == b"\x00\x01"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
