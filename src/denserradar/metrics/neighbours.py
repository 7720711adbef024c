"""Fixed-radius neighbour search of predicted points in a ground-truth cloud (the RPCD/RPCA kernel).

For every predicted point ``p`` (with a score) the kernel answers, in one pass:

* ``accurate[p]``: is there a GT point within ``δa`` (RPCA), and
* ``best[g]`` for every GT point ``g``: the largest score of the predicted points within ``δd``
  (``-inf`` if none), so that ``g`` is covered at threshold ``s`` iff ``best[g] > s`` (RPCD at every
  threshold at once).

Two engines give identical answers ("within" is inclusive: ``‖p − g‖ ≤ δ``, the distance computed as
``sqrt(dx² + dy² + dz²)`` like the naive reference):

* ``"grid"`` — a uniform hash grid of the GT (cell = max(δd, δa), points sorted by cell) scanned
  from each predicted point's 27 neighbouring cells in a numba kernel. The kernel releases the GIL;
  from ``_MIN_PARALLEL_QUERIES`` queries on it runs on ``numba.get_num_threads()`` Python threads,
  each over interleaved query blocks, the extra threads with private ``best`` rows merged by max
  (exact: max is order-free). Needs numba (optional; the CFAR part uses it too).
* ``"kdtree"`` — scipy ``cKDTree`` queries from the prediction side: ``k = 1`` with a distance bound
  for RPCA, then the ``k`` nearest within ``δd`` (k = 32, 4× more for balls that were full) for RPCD,
  only for the predictions that have a GT point within ``δd`` at all.

``"auto"`` picks ``"grid"`` when numba imports, else ``"kdtree"``. Both search from the prediction
side (N ≪ M queries) because the official approach — one ``query_ball_point`` per GT point — pays a
Python call per point of a dense GT.
"""

from __future__ import annotations

import threading
from functools import lru_cache

import numpy as np

from denserradar.optional import numba_available

ENGINES = ("auto", "grid", "kdtree")

# kd-tree engine: neighbours fetched per query at first; full balls are asked again with 4× as many
_K_NEIGHBOURS = 32

# grid engine: queries are dealt to threads in interleaved blocks of this many (load balance)
_BLOCK = 256
# below this many queries the grid kernel runs on one thread (a private score row costs O(M))
_MIN_PARALLEL_QUERIES = 4096


def _n_threads(n_queries: int) -> int:
    if n_queries < _MIN_PARALLEL_QUERIES:
        return 1
    import numba

    return max(1, int(numba.get_num_threads()))


def resolve_engine(engine: str) -> str:
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "auto":
        return "grid" if numba_available() else "kdtree"
    if engine == "grid" and not numba_available():
        raise ImportError("engine='grid' needs numba: pip install numba (or use engine='kdtree')")
    return engine


def query_order(xyz: np.ndarray, *, cell_m: float = 2.0, block: int = 2048, seed: int = 0) -> np.ndarray:
    """A permutation of ``(N, 3)`` query points that is good for spatial queries.

    Queries are sorted by a coarse voxel (``cell_m``) so that consecutive queries touch the same
    memory (a fully shuffled query set runs ~3× slower against a 1M-point tree), then cut into blocks
    of ``block`` queries put in random order, because scipy hands each worker one contiguous chunk
    and range-sorted inputs would otherwise give one worker all the dense part.
    """
    xyz = np.asarray(xyz)
    n = len(xyz)
    if n <= block:
        return np.arange(n)
    key = np.floor(xyz / cell_m).astype(np.int64)
    key -= key.min(axis=0)
    dims = key.max(axis=0) + 1
    order = np.argsort((key[:, 0] * dims[1] + key[:, 1]) * dims[2] + key[:, 2], kind="stable")
    n_blocks = -(-n // block)
    blocks = np.random.default_rng(seed).permutation(n_blocks)
    return np.concatenate([order[b * block:(b + 1) * block] for b in blocks])


class GTIndex:
    """Search structures of one GT cloud, built lazily and reused across methods and thresholds.

    Args:
        gt_xyz: ``(M, 3)`` float64 GT points (m), already validated.
    """

    def __init__(self, gt_xyz: np.ndarray):
        self.xyz = np.ascontiguousarray(gt_xyz, dtype=np.float64)
        self._tree = None
        self._grids: dict[float, tuple] = {}

    def __len__(self) -> int:
        return len(self.xyz)

    @property
    def tree(self):
        """``cKDTree`` of the GT (``None`` when empty); sliding-midpoint splits, 64-point leaves
        (about 2× faster to build for 1M points than scipy's defaults, same bounded-query speed)."""
        if self._tree is None and len(self.xyz):
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.xyz, leafsize=64, balanced_tree=False, compact_nodes=False)
        return self._tree

    def grid(self, cell_m: float) -> tuple:
        """Hash grid of cell ``cell_m``: ``(sorted xyz (M, 3), original index (M,), cell keys (C,),
        cell starts (C + 1,), origin (3,), dims (3,), dense)``; points sorted by linear cell key
        ``(ix·dims1 + iy)·dims2 + iz``.

        Dense layout (``dense=True``, when the bounding box holds at most ``max(8·M, 2²⁰)`` cells):
        ``starts`` has one entry per cell of the box (``keys`` empty), built by a counting sort in
        numba; otherwise only occupied cells are stored (``keys`` sorted, looked up by binary search).
        """
        if cell_m not in self._grids:
            use_numba = numba_available()
            # (N, 3).min(axis=0) runs a length-3 inner loop in numpy: ~10× slower than one numba pass
            lo, hi = _bounds()(self.xyz) if use_numba else (self.xyz.min(axis=0), self.xyz.max(axis=0))
            origin = lo - cell_m
            dims = (np.floor((hi - origin) / cell_m).astype(np.int64) + 2)
            n_cells = int(np.prod(dims))
            if use_numba and n_cells <= max(8 * len(self.xyz), 1 << 20):
                keys = np.zeros(0, dtype=np.int64)
                order, starts, sorted_xyz = _grid_builder()(self.xyz, origin, float(cell_m), dims)
                self._grids[cell_m] = (sorted_xyz, order, keys, starts, origin, dims, True)
                return self._grids[cell_m]
            else:
                cells = np.floor((self.xyz - origin) / cell_m).astype(np.int64)
                lin = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
                order = np.argsort(lin)
                lin = lin[order]
                starts = np.concatenate([[0], np.flatnonzero(np.diff(lin)) + 1, [len(lin)]]).astype(np.int64)
                keys = lin[starts[:-1]]
                dense = False
            self._grids[cell_m] = (np.ascontiguousarray(self.xyz[order]), order.astype(np.int64), keys, starts,
                                   origin, dims, dense)
        return self._grids[cell_m]


def match_scores(index: GTIndex, pred_xyz: np.ndarray, pred_score: np.ndarray, *, delta_density_m: float,
                 delta_accuracy_m: float, engine: str = "auto", workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """The RPCD/RPCA kernel (module docstring).

    Args:
        index: the GT's :class:`GTIndex` (``M`` points).
        pred_xyz: ``(N, 3)`` float64 predicted points (m); pred_score: ``(N,)`` finite scores.
        delta_density_m, delta_accuracy_m: δd, δa (m, inclusive).
        engine: ``"auto"``, ``"grid"`` or ``"kdtree"``.

    Returns:
        ``best`` ``(M,)`` float64 (max score within δd, ``-inf`` if none) and ``accurate`` ``(N,)`` bool.
    """
    engine = resolve_engine(engine)
    n_gt, n_pred = len(index), len(pred_xyz)
    best = np.full(n_gt, -np.inf)
    accurate = np.zeros(n_pred, dtype=bool)
    if n_gt == 0 or n_pred == 0:
        return best, accurate
    order = query_order(pred_xyz)
    q_xyz = np.ascontiguousarray(pred_xyz[order], dtype=np.float64)
    q_score = np.ascontiguousarray(pred_score[order], dtype=np.float64)
    if engine == "grid":
        sxyz, sidx, keys, starts, origin, dims, dense = index.grid(max(delta_density_m, delta_accuracy_m))
        acc_sorted = np.zeros(n_pred, dtype=np.bool_)
        cell = float(max(delta_density_m, delta_accuracy_m))
        n_threads = _n_threads(n_pred)
        scan = _grid_kernel()
        args = (sxyz, sidx, keys, starts, origin, dims, dense, cell, q_xyz, q_score, float(delta_density_m),
                float(delta_accuracy_m))
        if n_threads == 1:
            scan(*args, best, acc_sorted, 0, 1)
        else:
            # the kernel releases the GIL: thread t scans query blocks t, t + T, … (disjoint ``accurate``
            # entries); thread 0 writes into ``best``, the others into private rows merged (max) after
            rows = [best] + [np.full(n_gt, -np.inf) for _ in range(n_threads - 1)]
            threads = [threading.Thread(target=scan, args=(*args, rows[t], acc_sorted, t, n_threads))
                       for t in range(1, n_threads)]
            for th in threads:
                th.start()
            scan(*args, best, acc_sorted, 0, n_threads)
            for th in threads:
                th.join()
            for row in rows[1:]:
                np.maximum(best, row, out=best)
    else:
        acc_sorted = _kdtree_match(index.tree, n_gt, q_xyz, q_score, delta_density_m, delta_accuracy_m, best,
                                   workers)
    accurate[order] = acc_sorted
    return best, accurate


def _kdtree_match(tree, n_gt, q_xyz, q_score, dd, da, best, workers) -> np.ndarray:
    bound = float(np.nextafter(max(da, dd), np.inf))  # cKDTree's bound is strict: next float up = inclusive
    d_nn, _ = tree.query(q_xyz, k=1, distance_upper_bound=bound, workers=workers)
    accurate = d_nn <= da
    near = d_nn <= dd  # only these can cover a GT point
    xyz, score = q_xyz[near], q_score[near]
    slot = np.full(n_gt + 1, -np.inf)  # index n_gt absorbs scipy's "no neighbour"
    bound = float(np.nextafter(dd, np.inf))
    k = min(_K_NEIGHBOURS, n_gt)
    while len(xyz):
        dist, idx = tree.query(xyz, k=k, distance_upper_bound=bound, workers=workers)
        dist, idx = dist.reshape(len(xyz), k), idx.reshape(len(xyz), k)
        np.maximum.at(slot, idx.ravel(), np.repeat(score, k))
        if k == n_gt:
            break
        full = np.isfinite(dist[:, -1])  # the k-th neighbour is still inside: the ball may hold more
        xyz, score = xyz[full], score[full]
        k = min(4 * k, n_gt)
    np.maximum(best, slot[:n_gt], out=best)
    return accurate


@lru_cache(maxsize=1)
def _grid_kernel():
    """Compile (once; cached on disk) the hash-grid kernel."""
    import math

    from numba import njit

    @njit(cache=True, nogil=True)
    def scan(sxyz, sidx, keys, starts, origin, dims, dense, cell, q_xyz, q_score, dd, da, best, accurate,
             t, n_threads):
        """Queries of blocks ``t, t + n_threads, …`` (blocks of ``_BLOCK`` queries), into ``best``."""
        dd_lim = dd * dd * (1.0 + 1e-9)  # cheap square test first, exact sqrt test at the edge
        da_lim = da * da * (1.0 + 1e-9)
        n_keys = keys.shape[0]
        n = q_xyz.shape[0]
        for b0 in range(t * _BLOCK, n, n_threads * _BLOCK):
            for i in range(b0, min(b0 + _BLOCK, n)):
                px, py, pz = q_xyz[i, 0], q_xyz[i, 1], q_xyz[i, 2]
                fx = math.floor((px - origin[0]) / cell)
                fy = math.floor((py - origin[1]) / cell)
                fz = math.floor((pz - origin[2]) / cell)
                if fx < -1 or fy < -1 or fz < -1 or fx > dims[0] or fy > dims[1] or fz > dims[2]:
                    continue  # farther than one cell from every GT point
                cx, cy, cz = int(fx), int(fy), int(fz)
                s = q_score[i]
                acc = False
                z0, z1 = max(cz - 1, 0), min(cz + 2, dims[2])
                if z0 >= z1:
                    continue
                for ix in range(max(cx - 1, 0), min(cx + 2, dims[0])):
                    for iy in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                        base = (ix * dims[1] + iy) * dims[2]
                        # the z-neighbours are consecutive keys: one contiguous run of sorted points
                        if dense:
                            j0, j1 = starts[base + z0], starts[base + z1]
                        else:
                            a = np.searchsorted(keys, base + z0)
                            b = a
                            while b < n_keys and keys[b] < base + z1:
                                b += 1
                            j0, j1 = starts[a], starts[b]
                        for j in range(j0, j1):
                            dx = sxyz[j, 0] - px
                            dy = sxyz[j, 1] - py
                            dz = sxyz[j, 2] - pz
                            d2 = dx * dx + dy * dy + dz * dz
                            if d2 <= da_lim and not acc and math.sqrt(d2) <= da:
                                acc = True
                            if d2 <= dd_lim and math.sqrt(d2) <= dd:
                                g = sidx[j]
                                if s > best[g]:
                                    best[g] = s
                accurate[i] = acc

    return scan


@lru_cache(maxsize=1)
def _grid_builder():
    """Compile (once; cached on disk) the counting-sort build of the dense hash grid."""
    from numba import njit

    @njit(cache=True, nogil=True)
    def build(xyz, origin, cell, dims):
        n = xyz.shape[0]
        n_cells = dims[0] * dims[1] * dims[2]
        keys = np.empty(n, dtype=np.int64)
        starts = np.zeros(n_cells + 1, dtype=np.int64)
        for i in range(n):
            # xyz >= origin + cell, so truncation is the floor
            cx = int((xyz[i, 0] - origin[0]) / cell)
            cy = int((xyz[i, 1] - origin[1]) / cell)
            cz = int((xyz[i, 2] - origin[2]) / cell)
            k = (cx * dims[1] + cy) * dims[2] + cz
            keys[i] = k
            starts[k + 1] += 1
        for c in range(n_cells):
            starts[c + 1] += starts[c]
        fill = starts[:-1].copy()
        order = np.empty(n, dtype=np.int64)
        sorted_xyz = np.empty((n, 3), dtype=np.float64)
        for i in range(n):
            k = keys[i]
            j = fill[k]
            order[j] = i
            sorted_xyz[j, 0], sorted_xyz[j, 1], sorted_xyz[j, 2] = xyz[i, 0], xyz[i, 1], xyz[i, 2]
            fill[k] += 1
        return order, starts, sorted_xyz

    return build


@lru_cache(maxsize=1)
def _bounds():
    from numba import njit

    @njit(cache=True, nogil=True)
    def bounds(xyz):
        lo = xyz[0].copy()
        hi = xyz[0].copy()
        for i in range(1, xyz.shape[0]):
            for d in range(3):
                v = xyz[i, d]
                if v < lo[d]:
                    lo[d] = v
                elif v > hi[d]:
                    hi[d] = v
        return lo, hi

    return bounds
