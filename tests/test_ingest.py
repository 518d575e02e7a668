"""eval/ingest.py: a GPU run's archive is filed into models/NAME and eval/results/NAME."""

import io
import json
import tarfile

import numpy as np


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(f"./{name}")
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def test_an_archive_is_filed_with_its_summaries_in_the_cards_order(repo_script, tmp_path, monkeypatch):
    ingest = repo_script("eval/ingest.py")
    monkeypatch.setattr(ingest, "ROOT", str(tmp_path))
    archive = tmp_path / "run_n6_s0.tar"
    npz = io.BytesIO()
    np.savez_compressed(npz, accuracy=np.ones(3))
    summary = {"checkpoint": "/tmp/run_n6_s0", "device": {"device_kind": "NVIDIA H100 80GB HBM3"}}
    with tarfile.open(archive, "w") as tar:
        for mode in ("mjx_transfer", "leader3", "random", "sampled"):  # not the card's order
            _add(tar, f"summary_{mode}.json", json.dumps(summary).encode())
        _add(tar, "episodes_leader3.npz", npz.getvalue())
        _add(tar, "params.msgpack", b"\x80")
        _add(tar, "train.log", b"NVIDIA H100 80GB HBM3, 81559 MiB\nsaved /tmp/run_n6_s0/ckpt_1\n")
    model_dir, results_dir, summaries, device = ingest.ingest(str(archive), "pointmass-n6")
    assert device == "NVIDIA H100 80GB HBM3"
    assert [s.rsplit("/", 1)[1] for s in summaries] == [
        "summary_random.json", "summary_sampled.json", "summary_leader3.json", "summary_mjx_transfer.json"]
    assert all(json.load(open(s))["checkpoint"] == "models/pointmass-n6" for s in summaries)
    assert np.load(f"{results_dir}/episodes_leader3.npz")["accuracy"].tolist() == [1.0, 1.0, 1.0]
    assert open(f"{model_dir}/params.msgpack", "rb").read() == b"\x80"
    assert "runs/pointmass-n6/ckpt_1" in open(f"{results_dir}/train_h10080gbhbm3.log").read()
