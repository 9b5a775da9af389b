"""Start cells: the largest part of the lattice of whole moves, found as scipy finds connected components."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from distpatrol.env.fleet import lattice_cells
from distpatrol.env.moves import build_move_table
from distpatrol.maps import random_lake


def _largest_parts(mask: np.ndarray, length: int) -> list[set]:
    """Cells of each largest connected component of the graph of complete moves (several on a tie), by scipy."""
    moves = build_move_table(mask, length)
    cells = np.argwhere(mask)
    index = np.full(mask.shape, -1)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    landing = moves.landing[cells[:, 0], cells[:, 1]].astype(np.int64)
    complete = moves.complete[cells[:, 0], cells[:, 1]]
    src = np.broadcast_to(np.arange(len(cells))[:, None], complete.shape)
    graph = csr_matrix((np.ones(complete.sum()), (src[complete], index[landing[..., 0], landing[..., 1]][complete])),
                       shape=(len(cells), len(cells)))
    _, label = connected_components(graph, directed=False)
    sizes = np.bincount(label)
    return [set(map(tuple, cells[label == k].tolist())) for k in np.flatnonzero(sizes == sizes.max())]


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("length", [1, 2, 3])
def test_start_cells_are_the_largest_part(seed, length):
    mask = random_lake(seed, (40, 40), n_islands=3).mask
    got = lattice_cells(build_move_table(mask, length), np.argwhere(mask))
    assert set(map(tuple, got.tolist())) in _largest_parts(mask, length)
