"""The GroundTruth contract, checked on every benchmark: ranges, seeding, batching, partial resets, dynamics."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from distpatrol.benchmarks import BENCHMARKS, GroundTruth, make_ground_truth

FAST = {"shekel": {}, "algae_bloom": {"warmup_steps": (5, 30)}}


def build(name: str, mask: np.ndarray, batch: int, *, dynamic: bool = False, seeds=None):
    """A ground truth of ``batch`` lakes, reset from ``seeds`` (default 0..batch-1)."""
    truth = make_ground_truth(name, mask, batch, dynamic=dynamic, **FAST[name])
    truth.reset(np.arange(batch), np.arange(batch) if seeds is None else np.asarray(seeds))
    return truth


def test_factory_names_and_unknown_name():
    assert BENCHMARKS == ("shekel", "algae_bloom")
    with pytest.raises(ValueError, match="shekel, algae_bloom"):
        make_ground_truth("gaussian", np.ones((5, 5), bool), 1)


@pytest.mark.parametrize("name", BENCHMARKS)
@pytest.mark.parametrize("dynamic", [False, True])
def test_fields_are_normalised_over_water_and_zero_on_land(name, dynamic, island_lake):
    truth = build(name, island_lake, 3, dynamic=dynamic)
    assert isinstance(truth, GroundTruth) and truth.batch == 3 and truth.dynamic is dynamic
    for _ in range(3):
        field = truth.field
        assert field.shape == (3, *island_lake.shape) and field.dtype == np.float32
        assert (field[:, ~island_lake] == 0).all()
        water = field[:, island_lake]
        assert (water.min(axis=1) == 0).all() and (water.max(axis=1) == 1).all()
        truth.step()


@pytest.mark.parametrize("name", BENCHMARKS)
def test_read_returns_the_field_at_the_cells(name, island_lake):
    truth = build(name, island_lake, 2)
    rows = np.array([[5, 9, 0], [3, 3, 19]])
    cols = np.array([[5, 2, 0], [20, 4, 25]])
    values = truth.read(rows, cols)
    assert values.dtype == np.float32
    np.testing.assert_array_equal(values, truth.field[np.arange(2)[:, None], rows, cols])
    with pytest.raises(ValueError):
        truth.read(rows[:1], cols[:1])
    with pytest.raises(IndexError):
        truth.read(rows, cols + 10)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_same_seed_same_field_other_seed_other_field(name, island_lake):
    a, b = build(name, island_lake, 2, dynamic=True), build(name, island_lake, 2, dynamic=True)
    for _ in range(4):
        a.step()
        b.step()
    np.testing.assert_array_equal(a.field, b.field)
    assert not np.array_equal(a.field[0], a.field[1])


@pytest.mark.parametrize("name", BENCHMARKS)
@pytest.mark.parametrize("dynamic", [False, True])
def test_a_lake_depends_only_on_its_own_seed(name, dynamic, island_lake):
    alone = build(name, island_lake, 1, dynamic=dynamic, seeds=[7])
    crowd = build(name, island_lake, 4, dynamic=dynamic, seeds=[1, 2, 7, 3])
    others = build(name, island_lake, 4, dynamic=dynamic, seeds=[8, 9, 7, 5])
    for _ in range(5):
        for truth in (alone, crowd, others):
            truth.step()
    np.testing.assert_array_equal(crowd.field[2], alone.field[0])
    np.testing.assert_array_equal(others.field[2], alone.field[0])


@pytest.mark.parametrize("name", BENCHMARKS)
def test_partial_reset_changes_only_the_given_lakes(name, island_lake):
    kept, reset = build(name, island_lake, 3, dynamic=True), build(name, island_lake, 3, dynamic=True)
    for _ in range(3):
        kept.step()
        reset.step()
    reset.reset(np.array([1]), np.array([99]))
    fresh = build(name, island_lake, 1, dynamic=True, seeds=[99])
    for _ in range(3):
        for truth in (kept, reset, fresh):
            truth.step()
    np.testing.assert_array_equal(reset.field[[0, 2]], kept.field[[0, 2]])
    np.testing.assert_array_equal(reset.field[1], fresh.field[0])


@pytest.mark.parametrize("name", BENCHMARKS)
def test_static_fields_stay_and_dynamic_fields_move(name, island_lake):
    static, dynamic = build(name, island_lake, 2), build(name, island_lake, 2, dynamic=True)
    np.testing.assert_array_equal(static.field, dynamic.field)
    before = static.field.copy()
    for _ in range(40):
        static.step()
        dynamic.step()
    np.testing.assert_array_equal(static.field, before)
    assert (np.abs(dynamic.field - before).max(axis=(1, 2)) > 0.05).all()


@pytest.mark.parametrize("name", BENCHMARKS)
def test_field_is_a_read_only_view(name, island_lake):
    field = build(name, island_lake, 1).field
    with pytest.raises(ValueError):
        field[0, 5, 5] = 0.5


@pytest.mark.parametrize("name", BENCHMARKS)
def test_bad_use_raises_clear_errors(name, island_lake):
    truth = make_ground_truth(name, island_lake, 2)
    with pytest.raises(RuntimeError, match="reset"):
        truth.step()
    truth.reset(np.array([0]), np.array([1]))
    with pytest.raises(RuntimeError, match=r"\[1\]"):
        _ = truth.field
    with pytest.raises(ValueError, match="equal length"):
        truth.reset(np.array([0, 1]), np.array([1]))
    with pytest.raises(ValueError, match="0..1"):
        truth.reset(np.array([2]), np.array([1]))
    with pytest.raises(ValueError, match="repeated"):
        truth.reset(np.array([1, 1]), np.array([1, 2]))
    with pytest.raises(ValueError, match="batch"):
        make_ground_truth(name, island_lake, 0)


@pytest.mark.parametrize("name", BENCHMARKS)
def test_accepts_a_lake_object(name, island_lake):
    lake = SimpleNamespace(mask=island_lake, shape=island_lake.shape)
    truth = make_ground_truth(name, lake, 1, **FAST[name])
    truth.reset(np.array([0]), np.array([4]))
    np.testing.assert_array_equal(truth.field, build(name, island_lake, 1, seeds=[4]).field)
