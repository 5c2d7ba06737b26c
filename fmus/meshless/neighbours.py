"""Neighbour pairs from ball queries on a scipy cKDTree."""
import itertools

import numpy as np


def ball_pairs(tree, points, radius):
    """All tree points within ``radius`` of each query point, as flat pair arrays.

    tree: scipy.spatial.cKDTree of the sources; points (k, 3) m; radius scalar or (k,) m.
    Returns (rows, cols), int arrays of equal length: query index and source index of each pair
    (rows non-decreasing; the order within a row is the tree's, not sorted)."""
    lists = tree.query_ball_point(points, radius, return_sorted=False)
    lens = np.fromiter(map(len, lists), dtype=np.intp, count=len(lists))
    cols = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=int(lens.sum()))
    rows = np.repeat(np.arange(len(lists), dtype=np.intp), lens)
    return rows, cols
