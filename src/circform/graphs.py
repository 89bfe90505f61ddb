"""Connectivity graphs (Section II-A, Definition 3.1).

Robot ``i`` *sees* robot ``j`` when ``i -> j`` is an edge. Undirected graphs are symmetric. The
paper's experiments use the complete graph and the ring; the directed ring of Remark 5.1 (robot
``i`` sees only ``i + 1 mod n``) and arbitrary edge lists are here too.

Complete graphs and rings are stored by kind only, so that a ring of a million robots costs O(N)
memory and a complete graph of ten thousand builds no ``N x N`` array unless one is asked for.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from circform.errors import ConfigError, short_repr
from circform.registry import Registry, take_params

GRAPH_KINDS = ("complete", "ring", "directed_ring", "custom")
"""How a :class:`Graph` is stored (by structure, or a neighbour table); the kinds a config names
are the entries of :data:`GRAPHS`."""
DENSE_LIMIT = 20_000


def _check_n(n: Any, *, minimum: int = 2, field_name: str = "graph.n") -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise ConfigError(field_name, n, "expected an integer number of robots")
    if n < minimum:
        raise ConfigError(field_name, n, f"need at least {minimum} robots")
    return int(n)


@dataclass(frozen=True, eq=False)
class Graph:
    """A connectivity graph on ``n`` robots.

    Attributes:
        n: number of robots.
        kind: ``"complete"``, ``"ring"``, ``"directed_ring"`` or ``"custom"``.
        directed: whether ``i -> j`` may hold without ``j -> i``.
        table: for ``"custom"`` graphs, the ``(n, K)`` neighbour table (``-1`` padded).
    """

    n: int
    kind: str
    directed: bool = False
    table: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        _check_n(self.n)
        if self.kind not in GRAPH_KINDS:
            raise ConfigError("graph.kind", self.kind, f"allowed: {', '.join(GRAPH_KINDS)}")
        if self.kind == "ring" and self.n < 3:
            raise ConfigError("graph.n", self.n, "a ring needs at least 3 robots")
        if self.kind == "custom" and self.table is None:
            raise ConfigError("graph.table", None, "a custom graph needs a neighbour table")

    # -- structure ---------------------------------------------------------------------------

    @property
    def max_degree(self) -> int:
        """The largest out-degree ``K`` (the width of the neighbour table)."""
        if self.kind == "complete":
            return self.n - 1
        if self.kind == "ring":
            return 2
        if self.kind == "directed_ring":
            return 1
        assert self.table is not None
        return int(self.table.shape[1])

    def neighbor_table(self) -> np.ndarray:
        """``(n, K)`` int64 table: slot ``k`` of row ``i`` is the ``k``-th robot ``i`` sees.

        Padding is ``-1``. Complete graph: the robots ``0..n-1`` without ``i``, in order. Ring:
        ``[i + 1, i - 1] mod n``. Directed ring: ``[i + 1 mod n]``.
        """
        n = self.n
        i = np.arange(n, dtype=np.int64)[:, None]
        if self.kind == "complete":
            k = np.arange(n - 1, dtype=np.int64)[None, :]
            return k + (k >= i)
        if self.kind == "ring":
            return np.concatenate([(i + 1) % n, (i - 1) % n], axis=1)
        if self.kind == "directed_ring":
            return (i + 1) % n
        assert self.table is not None
        return self.table

    def out_degree(self) -> np.ndarray:
        """``(n,)`` number of robots each robot sees."""
        if self.kind == "custom":
            assert self.table is not None
            return (self.table >= 0).sum(axis=1)
        return np.full(self.n, self.max_degree, dtype=np.int64)

    def edges(self) -> np.ndarray:
        """``(E, 2)`` directed edges ``(i, j)``: robot ``i`` sees robot ``j``."""
        table = self.neighbor_table()
        rows = np.repeat(np.arange(self.n, dtype=np.int64), table.shape[1])
        cols = table.ravel()
        keep = cols >= 0
        return np.stack([rows[keep], cols[keep]], axis=1)

    def undirected_edges(self) -> np.ndarray:
        """``(E, 2)`` edges with ``i < j``, each pair once (an edge in either direction counts)."""
        e = self.edges()
        lo = np.minimum(e[:, 0], e[:, 1])
        hi = np.maximum(e[:, 0], e[:, 1])
        return np.unique(np.stack([lo, hi], axis=1), axis=0)

    def _check_dense(self) -> None:
        if self.n > DENSE_LIMIT:
            raise ConfigError(
                "graph.n", self.n, f"dense matrices are refused above {DENSE_LIMIT} robots"
            )

    def adjacency(self) -> np.ndarray:
        """``(n, n)`` 0/1 float matrix, ``A[i, j] = 1`` when robot ``i`` sees robot ``j``."""
        self._check_dense()
        a = np.zeros((self.n, self.n))
        e = self.edges()
        a[e[:, 0], e[:, 1]] = 1.0
        return a

    def laplacian(self) -> np.ndarray:
        """``L = D - A`` with ``D`` the out-degree matrix (Section II-A)."""
        a = self.adjacency()
        return np.diag(a.sum(axis=1)) - a

    def incidence(self) -> np.ndarray:
        """``(n, E)`` incidence matrix ``B`` of the undirected edges, ``L = B B^T`` when symmetric.

        Column ``e`` of edge ``(i, j)``, ``i < j``, has ``+1`` at ``i`` (source) and ``-1`` at
        ``j`` (sink). For the ring the edges are ordered ``(k, k+1 mod n)``, oriented so.
        """
        self._check_dense()
        if self.kind == "ring":
            pairs = np.stack([np.arange(self.n), (np.arange(self.n) + 1) % self.n], axis=1)
        else:
            pairs = self.undirected_edges()
        b = np.zeros((self.n, len(pairs)))
        cols = np.arange(len(pairs))
        b[pairs[:, 0], cols] = 1.0
        b[pairs[:, 1], cols] = -1.0
        return b

    def is_symmetric(self) -> bool:
        """Whether every edge ``i -> j`` has its reverse ``j -> i``."""
        if self.kind in ("complete", "ring"):
            return True
        e = self.edges()
        fwd = set(map(tuple, e.tolist()))
        return all((j, i) in fwd for i, j in fwd)

    def is_connected(self) -> bool:
        """Whether the graph, taken as undirected, is connected."""
        if self.kind != "custom":
            return True
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        e = self.edges()
        m = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(self.n, self.n))
        count, _ = connected_components(m, directed=True, connection="weak")
        return count == 1

    @property
    def is_cycle(self) -> bool:
        """Whether this is a ring (undirected or directed): the polygons ``{N/d}`` are defined."""
        return self.kind in ("ring", "directed_ring")

    def describe(self) -> dict[str, Any]:
        """A JSON-able description that :func:`graph_from_description` turns back into this graph.

        An undirected edge list is described by its undirected edges and stays undirected.
        """
        out: dict[str, Any] = {"kind": self.kind, "n": self.n}
        if self.kind == "custom":
            pairs = self.edges() if self.directed else self.undirected_edges()
            out = {"kind": "edges", "n": self.n, "edges": pairs.tolist(), "directed": self.directed}
        return out

    def warn_lost_guarantees(self, law_name: str) -> None:
        """Warn when this graph voids the paper's convergence guarantees for a law."""
        if not self.is_connected():
            warnings.warn(
                f"graph is disconnected: the convergence guarantee of {law_name} "
                "(Thm 3.3 / Prop 4.2 need a connected graph) is lost; each component "
                "balances on its own at best",
                stacklevel=3,
            )
        elif self.directed and self.kind != "directed_ring":
            warnings.warn(
                f"graph is directed: Theorems 3.3 and 3.5 for {law_name} assume an undirected "
                "graph; convergence is not guaranteed",
                stacklevel=3,
            )


def complete(n: int) -> Graph:
    """The complete graph: every robot sees every other (Section III-B)."""
    return Graph(_check_n(n), "complete", directed=False)


def ring(n: int) -> Graph:
    """The undirected ring: robot ``i`` sees ``i - 1`` and ``i + 1`` mod ``n`` (Section III-C)."""
    return Graph(_check_n(n, minimum=3), "ring", directed=False)


def directed_ring(n: int) -> Graph:
    """The directed ring of Remark 5.1: robot ``i`` sees only ``i + 1 mod n``."""
    return Graph(_check_n(n), "directed_ring", directed=True)


def _table_from_pairs(n: int, pairs: np.ndarray) -> np.ndarray:
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    pairs = pairs[order]
    degree = np.bincount(pairs[:, 0], minlength=n)
    width = max(int(degree.max(initial=0)), 1)
    table = np.full((n, width), -1, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    slot = np.arange(len(pairs)) - start[pairs[:, 0]]
    table[pairs[:, 0], slot] = pairs[:, 1]
    return table


def from_edges(n: int, edges: Any, *, directed: bool = False) -> Graph:
    """A graph from an edge list ``[(i, j), ...]``; undirected unless ``directed=True``.

    Raises:
        ConfigError: an index out of range, a self loop, or a malformed list.
    """
    n = _check_n(n)
    try:
        raw = np.asarray(edges)
        if raw.size and (raw.ndim != 2 or raw.shape[1] != 2):
            raise ValueError
    except (TypeError, ValueError):
        raise ConfigError("graph.edges", edges, "expected a list of [i, j] pairs") from None
    # never truncate 1.5 (or take 2.0 or true) as a robot index
    rows = edges if isinstance(edges, list | tuple) else None
    if rows is None and raw.size and raw.dtype.kind not in "iu":
        raise ConfigError("graph.edges", raw.dtype, "robot indices must be integers")
    for k, pair in enumerate(rows or ()):
        for value in pair:
            if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
                raise ConfigError(f"graph.edges[{k}]", pair, "robot indices must be integers")
    pairs = raw.astype(np.int64).reshape(-1, 2)
    if len(pairs) == 0:
        raise ConfigError(
            "graph.edges", edges, "needs at least one [i, j] pair (nobody sees anyone)"
        )
    bad = (pairs < 0) | (pairs >= n)
    if bad.any():
        raise ConfigError(
            "graph.edges",
            pairs[bad.any(axis=1)][0].tolist(),
            f"robot indices must be in 0..{n - 1}",
        )
    loops = pairs[:, 0] == pairs[:, 1]
    if loops.any():
        raise ConfigError("graph.edges", pairs[loops][0].tolist(), "self loops are not allowed")
    if not directed:
        pairs = np.concatenate([pairs, pairs[:, ::-1]])
    pairs = np.unique(pairs, axis=0)
    table = _table_from_pairs(n, pairs)
    graph = Graph(n, "custom", directed=directed, table=table)
    return _canonical(graph)


def from_adjacency(adjacency: Any) -> Graph:
    """A graph from an ``(n, n)`` 0/1 matrix, ``A[i, j] != 0`` when ``i`` sees ``j``."""
    try:
        a = np.asarray(adjacency, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            "graph.adjacency", short_repr(adjacency), "expected an (n, n) matrix of 0/1"
        ) from None
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ConfigError("graph.adjacency", a.shape, "expected a square (n, n) matrix")
    if not np.all(np.isfinite(a)):
        raise ConfigError("graph.adjacency", "non-finite entries", "entries must be 0 or 1")
    other = (a != 0) & (a != 1)
    if other.any():  # weights are not a graph: never read 2.5 silently as an edge
        i, j = (int(k) for k in np.argwhere(other)[0])
        raise ConfigError(f"graph.adjacency[{i}][{j}]", a[i, j], "entries must be 0 or 1")
    if np.any(np.diag(a) != 0):
        i = int(np.flatnonzero(np.diag(a))[0])
        raise ConfigError(f"graph.adjacency[{i}][{i}]", a[i, i], "self loops are not allowed")
    pairs = np.argwhere(a != 0)
    directed = not np.array_equal(a != 0, (a != 0).T)
    return from_edges(a.shape[0], pairs, directed=True) if directed else _undirected(a, pairs)


def _undirected(a: np.ndarray, pairs: np.ndarray) -> Graph:
    return from_edges(a.shape[0], pairs, directed=False)


def from_networkx(nx_graph: Any) -> Graph:
    """A graph from a networkx ``Graph`` or ``DiGraph``; nodes renumbered ``0..n-1``."""
    nodes = list(nx_graph.nodes())
    index = {node: k for k, node in enumerate(nodes)}
    pairs = [(index[u], index[v]) for u, v in nx_graph.edges()]
    return from_edges(len(nodes), pairs, directed=bool(nx_graph.is_directed()))


def _canonical(graph: Graph) -> Graph:
    """Recognise a custom graph that is exactly a complete graph or a ring."""
    n = graph.n
    for candidate in (complete(n), ring(n) if n >= 3 else None, directed_ring(n)):
        if candidate is None or candidate.directed != graph.directed:
            continue
        if candidate.max_degree != graph.max_degree:
            continue
        if np.array_equal(np.sort(candidate.neighbor_table(), 1), np.sort(graph.table, 1)):
            return candidate
    return graph


class _Size:
    """The part of a run config a graph kind needs: the number of robots."""

    def __init__(self, n: int) -> None:
        self.n = n


def _n_of(ctx: Any) -> int:
    n = getattr(ctx, "n", None)
    if n is None:
        raise ConfigError("robots.n", None, "a graph needs the number of robots")
    return n


@dataclass(frozen=True)
class CountedGraph:
    """A graph kind that the robot count alone determines (its section takes no keys)."""

    kind: str
    build: Callable[[int], Graph]

    def from_config(self, params: dict[str, Any], ctx: Any) -> Graph:
        take_params(params, "graph", self.kind, ())
        return self.build(_n_of(ctx))


class EdgeListGraph:
    """``[graph] kind = "edges"``: ``edges = [[i, j], ...]`` (required), ``directed`` (false)."""

    @staticmethod
    def from_config(params: dict[str, Any], ctx: Any) -> Graph:
        p = take_params(params, "graph", "edges", ("edges", "directed"), required=("edges",))
        directed = p.get("directed", False)
        if not isinstance(directed, bool | np.bool_):
            raise ConfigError("graph.directed", directed, "expected true or false")
        return from_edges(_n_of(ctx), p["edges"], directed=bool(directed))


GRAPHS = Registry("graph", default="complete")
"""Graph kinds by ``[graph] kind``: each builds a :class:`Graph` by ``from_config(params, ctx)``
(``ctx.n`` robots). A new kind is one class (or function with a ``from_config``) and one line.
``meta``: ``degree(n)`` the out-degree before the graph is built (size estimates);
``required`` the keys a kind cannot do without."""
GRAPHS.register("complete", CountedGraph("complete", complete), degree=lambda n: n - 1)
GRAPHS.register("ring", CountedGraph("ring", ring), degree=lambda n: 2)
GRAPHS.register("directed_ring", CountedGraph("directed_ring", directed_ring), degree=lambda n: 1)
GRAPHS.register("edges", EdgeListGraph, required=("edges",))


def parameterless_kinds() -> tuple[str, ...]:
    """The registered kinds a robot count alone determines (e.g. for ``--graph`` choices)."""
    return tuple(k for k in GRAPHS.names() if not GRAPHS.meta(k).get("required"))


def make_graph(kind: str, n: int, edges: Any = None, *, directed: bool = False) -> Graph:
    """Build a graph by its config name (a kind of :data:`GRAPHS`) for ``n`` robots.

    Args:
        kind: a name registered in :data:`GRAPHS` (``"custom"`` is read as ``"edges"``).
        n: number of robots.
        edges: the edge list when ``kind`` is ``"edges"``.
        directed: whether the edge list is directed.
    """
    kind = "edges" if kind == "custom" else kind
    params: dict[str, Any] = {"kind": kind}
    if kind == "edges":
        params.update(edges=edges, directed=directed)
    return GRAPHS.build(params, _Size(n))


def graph_from_description(description: dict[str, Any]) -> Graph:
    """The graph a :meth:`Graph.describe` dict describes (saved runs keep one)."""
    params = {k: v for k, v in description.items() if k != "n"}
    if params.get("kind") == "custom":  # files written before the registry
        params["kind"] = "edges"
    return GRAPHS.build(params, _Size(description["n"]))
