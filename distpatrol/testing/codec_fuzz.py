"""Coverage-guided fuzzing of every wire decoder with Atheris: `python -m distpatrol.testing.codec_fuzz CORPUS -runs=N`.

The first byte of an input picks the decoder, the rest is the message. Anything but a DecodeError
escaping a decoder is a finding (Atheris stops with a traceback and a non-zero exit).
`write_seeds(folder)` puts one valid message of each kind there, as the corpus to start from.
"""

from __future__ import annotations

import sys
from pathlib import Path

import atheris
import numpy as np

with atheris.instrument_imports(include=["distpatrol.transport"]):  # the whole decoder, nothing left out
    from distpatrol.transport.codec import Codec, DecodeError, Limits

from distpatrol.types import ReplayStatus, Sample, SampleInfo, StepBatch, StepState, WeightsMsg

CODEC = Codec(Limits(n_agents=2, height=4, width=5, trail_length=3, max_lakes=8, max_sample=16, max_message_bytes=1 << 16))
DECODERS = (
    CODEC.decode_step_batch, CODEC.decode_sample_request, CODEC.decode_sample, CODEC.decode_priorities,
    CODEC.decode_weights, CODEC.decode_credits, CODEC.decode_vae_examples, CODEC.decode_status,
)


def _state(rows: int) -> StepState:
    return StepState(
        idleness=np.zeros((rows, 4, 5), np.uint8), estimate=np.full((rows, 4, 5), 7, np.uint8),
        positions=np.ones((rows, 2, 2), np.int16), active=np.ones((rows, 2), bool), trail=np.zeros((rows, 2, 3, 2), np.int16),
    )


def seeds() -> list[bytes]:
    """One valid message of each kind, in DECODERS order."""
    index = np.arange(3)
    batch = StepBatch(
        worker=1, seq=5, version=2, lakes=np.arange(2), first=np.array([True, False]), state=_state(2),
        actions=np.zeros((2, 2), np.int8), rewards=np.ones((2, 2), np.float32), terminated=np.zeros((2, 2), bool),
        valid=np.ones((2, 2), bool),
    )
    sample = Sample(
        info=SampleInfo(index=index, generation=index, weight=np.ones(3, np.float32), q=np.ones(3)), state=_state(3),
        next_state=_state(3),
        agent=np.zeros(3, np.int64), action=index, reward=np.ones(3, np.float32), discount=np.ones(3, np.float32),
        version=index,
    )
    return [
        CODEC.encode_step_batch(batch), CODEC.encode_sample_request(8, 0.4, 1), CODEC.encode_sample(sample, 2),
        CODEC.encode_priorities(index, index, np.ones(3)), CODEC.encode_weights(WeightsMsg(1, b"w" * 32), "qnet"),
        CODEC.encode_credits(4, index),
        CODEC.encode_vae_examples(1, np.ones((2, 4, 5), bool), np.full((2, 4, 5), 0.5, np.float32), np.zeros((2, 4, 5), np.float32)),
        CODEC.encode_status(ReplayStatus(mass=3.0, min_q=1.0, size=3, ready=True), 3),
    ]


def write_seeds(folder: Path) -> None:
    """The seed corpus: each valid message behind the byte that picks its decoder."""
    folder.mkdir(parents=True, exist_ok=True)
    for which, message in enumerate(seeds()):
        (folder / f"seed-{which}").write_bytes(bytes([which]) + message)


def one_input(data: bytes) -> None:
    """Decode `data[1:]` with the decoder `data[0]` picks; only DecodeError may come out."""
    if not data:
        return
    try:
        DECODERS[data[0] % len(DECODERS)](data[1:])
    except DecodeError:
        pass


if __name__ == "__main__":
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
