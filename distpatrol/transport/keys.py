"""Every Zenoh key expression of a run, under `distpatrol/<run>/`."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

#: Networks whose parameters are broadcast.
NETS = ("qnet", "vae")

_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")


def _chunk(what: str, value: str) -> str:
    """`value` if it is one safe key chunk (letters, digits, `_`, `.`, `-`), else ValueError."""
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise ValueError(f"{what} {value!r}: expected a non-empty name of letters, digits, '_', '.' or '-'")
    return value


def _index(what: str, value: int) -> int:
    """`value` if it is an int >= 0 (not a bool), else ValueError."""
    if type(value) is not int or value < 0:
        raise ValueError(f"{what} {value!r}: expected an int >= 0")
    return value


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run; with `shard` k (replay.shards >= 2), its replay keys are shard k's.

    Examples:
        >>> keys = Keys("demo")
        >>> keys.transitions(3), keys.transitions_all, keys.params("qnet")
        ('distpatrol/demo/transitions/3', 'distpatrol/demo/transitions/*', 'distpatrol/demo/params/qnet')
        >>> keys.transitions_worker("distpatrol/demo/transitions/3")
        3
        >>> keys.sample, keys.for_shard(1).sample
        ('distpatrol/demo/replay/sample', 'distpatrol/demo/replay/1/sample')
    """

    run: str
    """Run name: letters, digits, `_`, `.` and `-`."""
    shard: int | None = None
    """The replay shard whose sample, status, priorities and credits keys these are (None: the one replay service)."""

    def __post_init__(self):
        _chunk("run", self.run)
        if self.shard is not None:
            _index("shard", self.shard)

    def for_shard(self, shard: int) -> Keys:
        """The same keys, with replay shard `shard`'s replay keys."""
        return dataclasses.replace(self, shard=shard)

    def replay_shards(self, shards: int) -> list[Keys]:
        """The keys of each of `shards` replay shards: these keys themselves with one replay service."""
        return [self] if shards == 1 else [self.for_shard(k) for k in range(shards)]

    @property
    def replay(self) -> str:
        """The prefix of the replay service's keys: `replay`, or `replay/<shard>`."""
        return f"{self.prefix}/replay" if self.shard is None else f"{self.prefix}/replay/{self.shard}"

    @property
    def prefix(self) -> str:
        """`distpatrol/<run>`."""
        return f"distpatrol/{self.run}"

    def transitions(self, worker: int) -> str:
        """Where worker `worker` publishes its StepBatches."""
        return f"{self.prefix}/transitions/{_index('worker', worker)}"

    @property
    def transitions_all(self) -> str:
        """Every worker's transitions (one `*` chunk)."""
        return f"{self.prefix}/transitions/*"

    def transitions_worker(self, key: str) -> int | None:
        """The worker id in a transitions key of this run, or None when `key` is not one."""
        head, _, tail = key.rpartition("/")
        if head != f"{self.prefix}/transitions" or not tail.isdigit() or not tail.isascii():
            return None
        return int(tail)

    @property
    def sample(self) -> str:
        """The replay service's sample queryable."""
        return f"{self.replay}/sample"

    @property
    def status(self) -> str:
        """The replay service's status queryable (priority mass, size, readiness: what a sharded learner splits by)."""
        return f"{self.replay}/status"

    @property
    def priorities(self) -> str:
        """Where the learner publishes new priorities."""
        return f"{self.replay}/priorities"

    @property
    def credits(self) -> str:
        """Where the replay service publishes insert credits (when replay.samples_per_insert is set)."""
        return f"{self.replay}/credits"

    def params(self, net: str) -> str:
        """Where the learner broadcasts the versioned parameters of `net` ("qnet" or "vae")."""
        if net not in NETS:
            raise ValueError(f"net {net!r}: expected one of {NETS}")
        return f"{self.prefix}/params/{net}"

    def vae_examples(self, worker: int) -> str:
        """Where worker `worker` publishes VAE training examples."""
        return f"{self.prefix}/vae/examples/{_index('worker', worker)}"

    @property
    def vae_examples_all(self) -> str:
        """Every worker's VAE training examples (one `*` chunk)."""
        return f"{self.prefix}/vae/examples/*"

    def alive(self, role: str, ident: int | str) -> str:
        """Liveliness token of one role instance, e.g. alive("worker", 2)."""
        ident = str(_index("ident", ident)) if isinstance(ident, int) else _chunk("ident", ident)
        return f"{self.prefix}/alive/{_chunk('role', role)}/{ident}"
