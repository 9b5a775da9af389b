"""Reverb-style rate limiting of replay inserts against samples, and the config check that rules out deadlocks."""

from __future__ import annotations

from distpatrol.config.errors import ConfigError
from distpatrol.config.schema import ReplayConfig


class RateLimiter:
    """Holds samples until `min_size` transitions were inserted, then keeps a samples-per-insert ratio.

    With a ratio r, the deviation d = (inserted - min_size) r - sampled (both counted in
    transitions) must stay within [-error_buffer, +error_buffer]: an insert that would push d above
    the buffer waits for samples, a sample that would push it below waits for inserts (Reverb's
    SampleToInsertRatio). Inserts are always allowed until min_size is reached. Nothing blocks: the
    caller asks `can_insert` / `can_sample` and acts or waits.

    While `excusing` (the replay service sets it when the learner has gone quiet), inserts are
    always allowed and the ones made are `excused`: left out of the ratio, so that when sampling
    comes back neither side has to make up for the time the learner was away.

    Examples:
        >>> limiter = RateLimiter(min_size=4, samples_per_insert=2.0, error_buffer=4.0)
        >>> limiter.insert(4)
        >>> limiter.can_sample(4), limiter.can_sample(5), limiter.can_insert(3)
        (True, False, False)
    """

    def __init__(self, *, min_size: int, samples_per_insert: float | None = None, error_buffer: float = 0.0):
        """Args:
        min_size: transitions inserted before the first sample.
        samples_per_insert: target sampled / inserted transitions; None = no ratio.
        error_buffer: allowed deviation from the ratio, in transitions.
        """
        self.min_size = min_size
        self.samples_per_insert = samples_per_insert
        self.error_buffer = error_buffer
        self.inserted = 0
        self.sampled = 0
        self.excused = 0
        """Transitions inserted while excusing, which the ratio leaves out."""
        self.excusing = False

    def _deviation(self, inserted: int, sampled: int) -> float:
        """How far sampling runs behind the ratio (positive: samples are owed), rounded towards 0 by its float error.

        The product's rounding must not push a deviation that is exactly the error buffer past it (with 2
        error_buffer = batch + step r the two sides would then both wait).
        """
        owed = (inserted - self.excused - self.min_size) * self.samples_per_insert
        deviation = owed - sampled
        slack = _ROUNDING * (abs(owed) + sampled)
        return max(deviation - slack, 0.0) if deviation > 0 else min(deviation + slack, 0.0)

    def can_insert(self, n: int) -> bool:
        """Whether `n` more inserted transitions keep sampling within the error buffer."""
        if self.samples_per_insert is None or self.excusing or self.inserted < self.min_size:
            return True
        return self._deviation(self.inserted + n, self.sampled) <= self.error_buffer

    def headroom(self) -> float:
        """Transitions that may still be inserted before sampling must catch up (inf with no ratio).

        Examples:
            >>> limiter = RateLimiter(min_size=4, samples_per_insert=2.0, error_buffer=4.0)
            >>> limiter.headroom(), limiter.insert(5), limiter.headroom()
            (6.0, None, 1.0)
        """
        if self.samples_per_insert is None or self.excusing:
            return float("inf")
        most = self.min_size + self.excused + (self.sampled + self.error_buffer) / self.samples_per_insert
        return max(0.0, most - self.inserted)

    def can_sample(self, batch_size: int) -> bool:
        """Whether a batch of `batch_size` may be sampled now."""
        if self.inserted < self.min_size:
            return False
        if self.samples_per_insert is None:
            return True
        return self._deviation(self.inserted, self.sampled + batch_size) >= -self.error_buffer

    def insert(self, n: int) -> None:
        """Record `n` inserted transitions."""
        self.inserted += n
        if self.excusing:
            self.excused += n

    def sample(self, batch_size: int) -> None:
        """Record a sampled batch."""
        self.sampled += batch_size


#: Relative float error allowed in a deviation (a few ulps of its terms).
_ROUNDING = 1e-12


def check_rate_limits(config: ReplayConfig, *, batch_size: int, inserts_per_step: int) -> None:
    """Reject replay settings that can never sample or that would deadlock acting against learning.

    Once min_size is reached, one side can always move if 2 error_buffer >= batch_size +
    inserts_per_step * samples_per_insert: an insert step waits only when the deviation exceeds
    error_buffer - inserts_per_step r, and then a sample batch fits, and vice versa.

    Args:
        config: the replay section.
        batch_size: transitions per learner sample.
        inserts_per_step: most agent-transitions one add brings (lakes x agents of a worker step).

    Raises:
        ConfigError: naming the key to change.
    """
    if batch_size < 1 or inserts_per_step < 1:
        raise ValueError(f"batch_size and inserts_per_step must be >= 1, got {batch_size}, {inserts_per_step}")
    if config.min_size > config.capacity:
        raise ConfigError(
            "replay.min_size",
            f"{config.min_size} exceeds replay.capacity = {config.capacity}: the buffer evicts before it may sample",
        )
    spi = config.samples_per_insert
    if spi is None:
        return
    needed = (batch_size + inserts_per_step * spi) / 2
    if config.error_buffer < needed:
        raise ConfigError(
            "replay.error_buffer",
            f"{config.error_buffer:g} is too small for samples_per_insert = {spi:g}: one sample batch of "
            f"{batch_size} and one insert step of {inserts_per_step} transitions need at least {needed:g}, "
            "or acting and learning wait for each other forever",
        )
