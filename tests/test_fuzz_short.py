"""A short, seeded fuzz run of the .rtb decoder and the input readers (CI's fuzz gate).

Runs the atheris harnesses in ``fuzz/`` for a fixed number of inputs with a fixed seed, over a
scratch copy of the corpus (``fuzz/corpus`` is never written). A crash (an exception outside
``RtcodecError``, a disagreement between decoding paths, an input over the time or memory limit)
fails the test with libFuzzer's report. Long runs: ``fuzz/README.md``.
"""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("atheris", reason="atheris is not installed (pip install .[fuzz])")

pytestmark = pytest.mark.slow  # atheris runs: about a minute of CPU

FUZZ = Path(__file__).resolve().parent.parent / "fuzz"
FLAGS = [
    "-seed=1",
    "-rss_limit_mb=512",
    "-timeout=20",
    "-print_final_stats=1",
]  # -timeout: a hang, with room for a loaded machine


def _run(tmp_path, script: str, *arguments: str, corpus: Path, runs: int) -> None:
    scratch = tmp_path / "scratch"
    shutil.copytree(corpus, scratch)
    artifacts = tmp_path / "artifacts"
    artifacts.mkdir()
    command = [
        sys.executable,
        str(FUZZ / script),
        *arguments,
        str(scratch),
        f"-runs={runs}",
        f"-artifact_prefix={artifacts}/",
        *FLAGS,
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"fuzzer found a crash (inputs in {artifacts}):\n{result.stderr[-4000:]}"
    assert not any(artifacts.iterdir())


def test_rtb_decoder_short_fuzz(tmp_path):
    _run(tmp_path, "fuzz_rtb.py", corpus=FUZZ / "corpus" / "rtb", runs=2000)


@pytest.mark.parametrize("reader", ["pc2", "mdd", "obj", "glb", "npz"])
def test_reader_short_fuzz(tmp_path, reader):
    _run(tmp_path, "fuzz_readers.py", reader, corpus=FUZZ / "corpus" / "readers" / reader, runs=500)
