"""Replay the fuzz corpora through the fuzzers' own functions (Pillow's pattern).

Every file under ``fuzz/corpus/rtb/`` (seeds, minimised fuzzer finds, ``regressions/``) goes
through :func:`fuzz/fuzz_rtb.py::fuzz_one`: only ``RtcodecError`` may escape (numpy
RuntimeWarnings count as escapes), the decoding paths must agree, and no input may take more than
:data:`SLOW_INPUT_CPU_SECONDS` of this process's CPU time (CPU, not wall-clock time: a loaded machine
does not make an input slow; a hang or a quadratic blow-up still does). ``fuzz/corpus/readers/<format>/``
goes through ``fuzz/fuzz_readers.py`` the same way.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

FUZZ_DIR = Path(__file__).resolve().parent.parent / "fuzz"
RTB_CORPUS = sorted(p for p in (FUZZ_DIR / "corpus" / "rtb").rglob("*") if p.is_file())
READER_CORPUS = sorted(p for p in (FUZZ_DIR / "corpus" / "readers").rglob("*") if p.is_file())
SLOW_INPUT_CPU_SECONDS = 2.0  # the fuzz harnesses' target is 1 s on a quiet core


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, FUZZ_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_corpus_is_present_and_small():
    assert len(RTB_CORPUS) >= 20
    assert any("regressions" in p.parts for p in RTB_CORPUS)
    assert sum(p.stat().st_size for p in RTB_CORPUS + READER_CORPUS) < 2 << 20


@pytest.mark.filterwarnings("error::RuntimeWarning")  # bad data is an error, not numpy overflow warnings
@pytest.mark.parametrize("path", RTB_CORPUS, ids=lambda p: str(p.relative_to(FUZZ_DIR / "corpus" / "rtb")))
def test_rtb_corpus_input(path):
    fuzz_rtb = sys.modules.get("fuzz_rtb") or _load("fuzz_rtb")
    start = time.process_time()
    fuzz_rtb.fuzz_one(path.read_bytes())
    assert time.process_time() - start < SLOW_INPUT_CPU_SECONDS


@pytest.mark.parametrize("path", READER_CORPUS, ids=lambda p: str(p.relative_to(FUZZ_DIR / "corpus" / "readers")))
def test_reader_corpus_input(path):
    fuzz_readers = sys.modules.get("fuzz_readers") or _load("fuzz_readers")
    start = time.process_time()
    fuzz_readers.fuzz_file(path.relative_to(FUZZ_DIR / "corpus" / "readers").parts[0], path.read_bytes())
    assert time.process_time() - start < SLOW_INPUT_CPU_SECONDS
