"""VRP baseline (paper §5.4): OR-Tools tours over the move lattice, followed cyclically by each agent."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from distpatrol.agents.heuristics.preference import EpisodeWatch, act_safely
from distpatrol.errors import InputError

#: Transit costs are travel distances in cells times this factor, rounded to integers.
DISTANCE_SCALE = 100
#: Weight of the longest-minus-shortest tour length in the objective (balances the vehicles).
SPAN_COST = 100


@dataclass(frozen=True, eq=False)
class Lattice:
    """The water cells of one lattice class (row % d_move, col % d_move) and the complete moves between them."""

    cells: np.ndarray
    """(M, 2) int64: the nodes' cells."""
    node_of: np.ndarray
    """(H, W) int64: node index of each cell, -1 off the lattice."""
    hop: np.ndarray
    """(M, 8) int64: node reached by each complete move, -1 where the move is not complete."""
    step: np.ndarray
    """(M, 8) float64: travel distance of each move in cells."""
    dist: np.ndarray
    """(M, M) float64: shortest travel distance in cells along complete moves (inf between components)."""


def build_lattice(moves, mask: np.ndarray, cell, spacing: int) -> Lattice:
    """The lattice class of `cell` on `mask` with all-pairs shortest travel distances."""
    h, w = mask.shape
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    on = mask & (rows % spacing == cell[0] % spacing) & (cols % spacing == cell[1] % spacing)
    cells = np.argwhere(on).astype(np.int64)
    node_of = np.full((h, w), -1, dtype=np.int64)
    node_of[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    landing = moves.landing[cells[:, 0], cells[:, 1]].astype(np.int64)  # (M, 8, 2)
    complete = moves.complete[cells[:, 0], cells[:, 1]]
    hop = np.where(complete, node_of[landing[..., 0], landing[..., 1]], -1)
    src = np.broadcast_to(np.arange(len(cells))[:, None], hop.shape)
    cost = moves.travelled[cells[:, 0], cells[:, 1]].astype(np.float64)
    graph = csr_matrix((cost[complete], (src[complete], hop[complete])), shape=(len(cells), len(cells)))
    dist = shortest_path(graph, method="D", directed=True)
    return Lattice(cells=cells, node_of=node_of, hop=hop, step=cost, dist=dist)


def solve_tours(dist: np.ndarray, depots: np.ndarray, time_limit_s: float) -> list[np.ndarray]:
    """Closed tours (one per depot, each starting and ending there) that together visit every node of `dist`.

    OR-Tools routing over the integer transit matrix `dist` * DISTANCE_SCALE with a distance
    dimension whose global span is penalised, improved by GUIDED_LOCAL_SEARCH for `time_limit_s`
    seconds from `first_tours`. Any solution found counts (under a time limit the status is 2, not 1); when the
    search finds none in time (a busy machine, a short limit), the tours it started from are the answer.
    """
    matrix = np.rint(dist * DISTANCE_SCALE).astype(np.int64)
    depots = [int(d) for d in depots]
    manager = pywrapcp.RoutingIndexManager(len(matrix), len(depots), depots, depots)
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(matrix.tolist())
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    routing.AddDimension(transit, 0, int(matrix.max()) * len(matrix) + 1, True, "Distance")
    routing.GetDimensionOrDie("Distance").SetGlobalSpanCostCoefficient(SPAN_COST)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromNanoseconds(int(time_limit_s * 1e9))
    routing.CloseModelWithParameters(params)
    routes = first_tours(dist, np.asarray(depots))
    first = routing.ReadAssignmentFromRoutes([r.tolist() for r in routes], True)
    solution = None if first is None else routing.SolveFromAssignmentWithParameters(first, params)
    if solution is None:  # nothing within the limit, not even the starting tours completed: those are the answer
        return [np.array([d, *r.tolist(), d], dtype=np.int64) for d, r in zip(depots, routes)]
    tours = []
    for vehicle in range(len(depots)):
        index, tour = routing.Start(vehicle), []
        while not routing.IsEnd(index):
            tour.append(manager.IndexToNode(index))
            index = solution.Value(routing.NextVar(index))
        tour.append(manager.IndexToNode(index))
        tours.append(np.asarray(tour, dtype=np.int64))
    return tours


def first_tours(dist: np.ndarray, depots: np.ndarray) -> list[np.ndarray]:
    """The search's first solution: one path-cheapest-arc tour of all nodes cut into equal-length legs, one per depot.

    Returns each vehicle's nodes between its depot visits. The split balances the fleet from the
    start (a global-span objective alone barely moves the N-vehicle path-cheapest-arc solution,
    which leaves most vehicles idle); legs go to depots by minimum total connection distance.
    """
    seen = np.zeros(len(dist), dtype=bool)
    seen[depots] = True
    here, order = int(depots[0]), []
    while not seen.all():
        here = int(np.where(seen, np.inf, dist[here]).argmin())
        seen[here] = True
        order.append(here)
    order = np.asarray(order, dtype=np.int64)
    if not len(order):
        return [order] * len(depots)
    legs = np.concatenate([[0.0], np.cumsum(dist[order[:-1], order[1:]])])
    pieces = np.split(order, np.searchsorted(legs, legs[-1] * np.arange(1, len(depots)) / len(depots)))
    join = np.array([[dist[d, p[0]] + dist[p[-1], d] if len(p) else 0.0 for p in pieces] for d in depots])
    _, piece_of = linear_sum_assignment(join)
    return [pieces[k] for k in piece_of]


@dataclass(eq=False)
class _LakeRoutes:
    """One lake's tours as cyclic node sequences and each agent's next target in its cycle."""

    lattice: Lattice
    cycles: np.ndarray
    """(N, longest) int64: agent i's tour without the closing depot, padded with its depot."""
    lengths: np.ndarray
    """(N,) int64: nodes in each cycle."""
    target: np.ndarray
    """(N,) int64: index in the cycle of the node each agent heads for."""


class VRPPlanner:
    """Each agent repeats its OR-Tools tour, moving by shortest paths between tour nodes through safe consensus.

    Nodes: the water cells of agent 0's start lattice class (spacing d_move = movement_length)
    reachable from it by complete moves. Tours are solved at the first step of each episode and
    cached by the start cells, so fixed starts solve once. An agent pushed off its path by safe
    consensus re-routes from where it is; an agent with an empty tour stays.
    """

    name = "vrp"

    def __init__(self, env, *, time_limit_s: float = 2.0):
        self.time_limit_s = time_limit_s
        self._lattices: dict[tuple[int, int], Lattice] = {}
        self._tours: dict[tuple, list[np.ndarray]] = {}
        self._lakes: list[_LakeRoutes | None] = [None] * env.batch
        self._watch = EpisodeWatch()

    def reset(self, index: np.ndarray) -> None:
        """Plan lakes `index` again at their next step."""
        self._watch.forget(index)

    def tour_cells(self, lake: int) -> list[np.ndarray]:
        """Closed tours of lake `lake` as (len, 2) cells, one per agent (planned at the episode's first act)."""
        routes = self._lakes[lake]
        return [
            routes.lattice.cells[np.append(cycle[:n], cycle[0])] for cycle, n in zip(routes.cycles, routes.lengths)
        ]

    def act(self, env) -> np.ndarray:
        """(B, N) safe actions toward each agent's next tour node, -1 where an agent must stay."""
        for b in self._watch.fresh(env):
            self._lakes[b] = self._plan(env, env.positions[b].astype(np.int64))
        values = np.full((env.batch, env.n_agents, env.moves.complete.shape[2]), -np.inf)
        stay = np.zeros((env.batch, env.n_agents), dtype=bool)
        for b, routes in enumerate(self._lakes):
            values[b], stay[b] = _step_values(routes, env.positions[b].astype(np.int64))
        return act_safely(env, values, stay)

    def _plan(self, env, starts: np.ndarray) -> _LakeRoutes:
        """Solve (or recall) the tours from `starts` (N, 2) on agent 0's lattice."""
        spacing = env.cfg.movement_length
        key = (int(starts[0, 0]) % spacing, int(starts[0, 1]) % spacing)
        if key not in self._lattices:
            self._lattices[key] = build_lattice(env.moves, env.mask, starts[0], spacing)
        lattice = self._lattices[key]
        depots = _depot_nodes(lattice, starts, spacing)
        component = np.flatnonzero(np.isfinite(lattice.dist[depots[0]]))
        starts_key = tuple(map(tuple, starts.tolist()))
        if starts_key not in self._tours:
            sub = lattice.dist[np.ix_(component, component)]
            tours = solve_tours(sub, np.searchsorted(component, depots), self.time_limit_s)
            self._tours[starts_key] = [component[t] for t in tours]
        cycles = [t[:-1] for t in self._tours[starts_key]]
        lengths = np.array([len(c) for c in cycles], dtype=np.int64)
        padded = np.array([np.pad(c, (0, lengths.max() - len(c)), mode="edge") for c in cycles])
        return _LakeRoutes(lattice, padded, lengths, 1 % lengths)


def _depot_nodes(lattice: Lattice, starts: np.ndarray, spacing: int) -> np.ndarray:
    """Node index of every start; InputError for a start off agent 0's lattice or out of its reach (fixed starts only)."""
    r0, c0 = starts[0]
    nodes = lattice.node_of[starts[:, 0], starts[:, 1]]
    for i, ((r, c), node) in enumerate(zip(starts, nodes)):
        if node < 0 or not np.isfinite(lattice.dist[nodes[0], node]):
            where = "off the lattice of" if node < 0 else "not reachable by whole moves from"
            raise InputError(
                f"VRP: agent {i} starts at cell ({r}, {c}), {where} agent 0's start ({r0}, {c0}) "
                f"(lattice spacing d_move = {spacing}: rows = {r0 % spacing} and cols = {c0 % spacing} "
                f"mod {spacing}); place every start on that lattice (env.start_lattice or env.start_positions)"
            )
    return nodes


def _step_values(routes: _LakeRoutes, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consensus values (N, 8) = minus the travel to each agent's next tour node through each move, and who stays."""
    lattice, agents = routes.lattice, np.arange(len(positions))
    here = lattice.node_of[positions[:, 0], positions[:, 1]]
    arrived = routes.cycles[agents, routes.target] == here
    routes.target = np.where(arrived, (routes.target + 1) % routes.lengths, routes.target)
    goal = routes.cycles[agents, routes.target]
    hop = lattice.hop[here]  # (N, 8)
    to_go = lattice.step[here] + lattice.dist[np.maximum(hop, 0), goal[:, None]]
    return np.where(hop >= 0, -to_go, -np.inf), routes.lengths <= 1
