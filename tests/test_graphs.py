import networkx as nx
import numpy as np
import pytest

from circform import graphs
from circform.errors import ConfigError


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_complete_table_and_laplacian(n):
    g = graphs.complete(n)
    table = g.neighbor_table()
    assert table.shape == (n, n - 1)
    for i in range(n):
        assert sorted(table[i]) == [j for j in range(n) if j != i]
    lap = g.laplacian()
    # Remark 3.4: L_c = n I - 1 1^T for the complete graph (unnormalised)
    np.testing.assert_array_equal(lap, n * np.eye(n) - np.ones((n, n)))


@pytest.mark.parametrize("n", [3, 4, 7])
def test_ring_incidence_gives_laplacian(n):
    g = graphs.ring(n)
    b = g.incidence()
    assert b.shape == (n, n)
    np.testing.assert_array_equal(b @ b.T, g.laplacian())
    np.testing.assert_array_equal(b.sum(axis=0), np.zeros(n))
    assert list(g.neighbor_table()[0]) == [1, n - 1]


def test_directed_ring_sees_next():
    g = graphs.directed_ring(5)
    assert g.neighbor_table()[:, 0].tolist() == [1, 2, 3, 4, 0]
    assert g.directed and not g.is_symmetric()


def test_constructors_agree():
    n = 6
    edges = [(i, (i + 1) % n) for i in range(n)]
    a = graphs.from_edges(n, edges)
    assert a.kind == "ring"  # recognised
    nxg = nx.cycle_graph(n)
    b = graphs.from_networkx(nxg)
    c = graphs.from_adjacency(nx.to_numpy_array(nxg))
    for g in (a, b, c):
        np.testing.assert_array_equal(g.adjacency(), graphs.ring(n).adjacency())
    d = graphs.from_edges(4, [(0, 1), (1, 2)], directed=True)
    assert d.kind == "custom" and d.directed
    np.testing.assert_array_equal(d.out_degree(), [1, 1, 0, 0])


def test_laplacian_kernel_counts_components():
    g = graphs.from_edges(6, [(0, 1), (1, 2), (3, 4), (4, 5)])
    eig = np.linalg.eigvalsh(g.laplacian())
    assert np.sum(np.abs(eig) < 1e-12) == 2
    assert not g.is_connected()
    with pytest.warns(UserWarning, match="disconnected"):
        g.warn_lost_guarantees("law (17)")


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: graphs.complete(1), "at least 2"),
        (lambda: graphs.ring(2), "at least 3"),
        (lambda: graphs.from_edges(3, [(0, 0)]), "self loops"),
        (lambda: graphs.from_edges(3, [(0, 5)]), "0..2"),
        (lambda: graphs.from_edges(3, [[0, 1, 2]]), "pairs"),
        (lambda: graphs.from_adjacency(np.ones((3, 3))), "self loops"),
        (lambda: graphs.from_adjacency(np.ones((3, 2))), "square"),
        (lambda: graphs.make_graph("star", 4), "allowed"),
    ],
)
def test_bad_graphs_raise_clear_errors(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


def test_large_complete_graph_builds_no_dense_matrix():
    g = graphs.complete(30_000)
    assert g.max_degree == 29_999
    with pytest.raises(ConfigError, match="dense"):
        g.adjacency()


def test_simulate_warns_when_guarantee_is_lost():
    from circform.laws import BearingOnlyLaw
    from circform.sim import random_initial_states, simulate

    g = graphs.from_edges(4, [(0, 1), (2, 3)])
    x0 = random_initial_states(np.random.default_rng(0), 1, 4, arena=2.0)
    with pytest.warns(UserWarning, match="disconnected"):
        simulate(x0, graph=g, law=BearingOnlyLaw(0.2, 0.1), v=0.2, dt=0.1, t_final=1.0)
