"""rtenc --scheduler: windows encoded as tasks on a (local) Dask cluster give the same bytes."""

import pytest

from rtcodec.cli import rtenc
from rtcodec.io import write_animation
from rtcodec.samples import sample_animation

distributed = pytest.importorskip("distributed", reason="the dask extra (distributed) is not installed")

pytestmark = pytest.mark.slow  # a Dask cluster started, and a connection left to time out


def test_scheduler_gives_the_same_bytes_as_one_process(tmp_path):
    animation = sample_animation(frame_count=24)
    source = tmp_path / "in.npz"
    write_animation(source, animation)
    local, remote = tmp_path / "local.rtb", tmp_path / "remote.rtb"
    assert rtenc.main([str(source), "-o", str(local), "--tol", "0.01", "--window", "8", "-q"]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        assert (
            rtenc.main(
                [
                    str(source),
                    "-o",
                    str(remote),
                    "--tol",
                    "0.01",
                    "--window",
                    "8",
                    "--scheduler",
                    cluster.scheduler_address,
                    "-q",
                ]
            )
            == 0
        )
    assert remote.read_bytes() == local.read_bytes()


def test_unreachable_scheduler_is_a_clear_error(tmp_path, capsys):
    source = tmp_path / "in.npz"
    write_animation(source, sample_animation(frame_count=4))
    code = rtenc.main(
        [str(source), "-o", str(tmp_path / "x.rtb"), "--tol", "0.01", "--scheduler", "tcp://127.0.0.1:9", "-q"]
    )
    assert code == 1
    err = capsys.readouterr().err
    assert "Dask scheduler" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.rtb").exists()
