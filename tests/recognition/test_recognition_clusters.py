"""Clusters A / B / C by the 40 px centre rule (paper sections 2.3, 2.4.4)."""

from __future__ import annotations

import numpy as np
import pytest

from litchi_torch.errors import InputError
from litchi_torch.recognition.circles import Circle
from litchi_torch.recognition.clusters import category_of, cluster_fruit, link_components


def _bfs_components(points: np.ndarray, distance: float) -> list[frozenset[int]]:
    """Reference: breadth-first search over the pairs closer than ``distance``."""
    n, seen, comps = len(points), set(), []
    for s in range(n):
        if s in seen:
            continue
        comp, todo = {s}, [s]
        while todo:
            i = todo.pop()
            for j in range(n):
                if j not in comp and np.hypot(*(points[i] - points[j])) < distance:
                    comp.add(j)
                    todo.append(j)
        seen |= comp
        comps.append(frozenset(comp))
    return comps


@pytest.mark.parametrize("seed", range(5))
def test_components_match_bfs_on_random_points(seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 300, (int(rng.integers(1, 60)), 2))
    labels = link_components(pts, 40)
    ours = {frozenset(np.nonzero(labels == k)[0].tolist()) for k in range(labels.max() + 1)}
    assert ours == set(_bfs_components(pts, 40))
    assert labels[0] == 0 and (np.diff(np.unique(labels, return_index=True)[1]) > 0).all()


def test_hand_made_layout():
    cs = [
        Circle(50, 50, 20),  # A alone
        Circle(200, 50, 20),
        Circle(235, 60, 18),  # B: 36.4 px apart
        Circle(100, 200, 20),
        Circle(139, 200, 20),
        Circle(178, 200, 20),
        Circle(139, 235, 15),  # C: chain
        Circle(400, 50, 20),
        Circle(440, 50, 20),  # exactly 40 px: not linked -> two A
    ]
    clusters = cluster_fruit(cs, (300, 480), 40)
    assert [(c.category, c.members) for c in clusters] == [
        ("A", (0,)),
        ("B", (1, 2)),
        ("C", (3, 4, 5, 6)),
        ("A", (7,)),
        ("A", (8,)),
    ]
    b = clusters[1]
    assert b.box == (180, 30, 253, 78)
    assert b.centre == ((180 + 253) / 2, (30 + 78) / 2)
    assert clusters[2].box == (80, 180, 198, 250)
    assert clusters[0].to_dict() == {"category": "A", "members": [0], "box": [30, 30, 70, 70], "centre": [50, 50]}
    assert cluster_fruit([], (10, 10), 40) == []


def test_categories_and_bad_input():
    assert [category_of(n) for n in (1, 2, 3, 7)] == ["A", "B", "C", "C"]
    with pytest.raises(InputError):
        category_of(0)
    with pytest.raises(InputError):
        link_components(np.array([[0, np.nan]]), 40)


def test_cluster_box_is_union_of_mask_extents():
    a = Circle(50.0, 50.0, 10.0, extent=(38.0, 35.0, 60.0, 61.0))
    b = Circle(70.0, 52.0, 10.0)  # no extent: its square (60, 42, 80, 62)
    (cl,) = cluster_fruit([a, b], (100, 100), 40.0)
    assert cl.category == "B" and cl.box == (38.0, 35.0, 80.0, 62.0)


def test_cluster_labels_circle_mask_union_and_seen_box():
    # a: a leaf hides its left part (mask box from x 46); b: its mask reaches past its circle (to y 64).
    a = Circle(50.0, 50.0, 10.0, extent=(46.0, 41.0, 59.0, 59.0))
    b = Circle(70.0, 52.0, 10.0, extent=(61.0, 43.0, 79.0, 64.0))
    seen = (46.0, 41.0, 79.0, 64.0)
    want = {"mask": seen, "circle": (40.0, 40.0, 80.0, 62.0), "union": (40.0, 40.0, 80.0, 64.0)}
    for labels, box in want.items():
        (cl,) = cluster_fruit([a, b], (100, 100), 40.0, labels)
        assert cl.box == box and cl.seen == seen, labels
        assert (cl.seen_box is None) == (box == seen)
    with pytest.raises(InputError, match="union"):
        cluster_fruit([a], (100, 100), 40.0, "both")
