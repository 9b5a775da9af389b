"""Coverage-guided fuzzing of every decoder with Atheris (skipped where Atheris does not install)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("atheris")


def test_atheris_finds_nothing_but_decode_errors(tmp_path):
    from distpatrol.testing.codec_fuzz import write_seeds

    corpus = tmp_path / "corpus"
    write_seeds(corpus)
    run = subprocess.run(
        [sys.executable, "-m", "distpatrol.testing.codec_fuzz", str(corpus), "-runs=100000", "-max_len=4096",
         f"-artifact_prefix={tmp_path}/", "-seed=1"],
        capture_output=True, text=True, timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Done 100000 runs" in run.stderr and not list(tmp_path.glob("crash-*"))
    assert len(list(corpus.iterdir())) > 6  # it found new coverage beyond the seeds


def test_the_seeds_are_valid_messages_of_every_kind():
    from distpatrol.testing.codec_fuzz import DECODERS, seeds

    for decode, message in zip(DECODERS, seeds(), strict=True):
        decode(message)  # raises DecodeError if a seed were malformed
