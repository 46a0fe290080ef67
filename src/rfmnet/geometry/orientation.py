"""Outward orientation: the normals of point clouds and the winding of mesh faces.

DiffusionNet's gradient features fix the tangent plane's handedness with the normal, so a shape
whose normals point inward looks mirrored to the network (its maps flip left and right); the same
holds for a region whose normals are flipped against the rest of the shape. Both inputs are made
consistent and outward here.

Point clouds (:func:`orient_cloud_normals`), given unoriented PCA normals:

1. every pair of neighbours gets the relation between its two signs that fits its geometry
   (:func:`_edge_relations`): inside one sheet of the surface (the edge in both tangent planes)
   outward normals agree; across a thin gap (the edge along both normals: an arm against the
   torso, two legs, the two sides of a thin part) they point to opposite sides of the edge.
   Hoppe's rule (1992), "neighbours agree", applied across a gap flips the far side, and the two
   sheets' parallel normals made that edge the cheapest one of his spanning tree. The signs then
   satisfy all relations at once as well as possible (:func:`_synchronized_signs`, a relaxed Z2
   synchronization): a tree takes one relation per branch, and one wrong relation flipped
   everything beyond it (a whole head or arm on the embedded clouds);
2. a few rounds of local votes flip a point whose in-plane neighbours mostly disagree with it;
3. each connected piece gets its global sign from the divergence theorem: for outward normals of
   a closed surface ``sum_i a_i n_i . (p_i - c) = 3 * volume > 0``. When that sum is small against
   ``sum_i a_i |n_i . (p_i - c)|`` (an open or flat piece), the piece's point farthest from its
   centroid decides instead, and a warning says so.

Meshes (:func:`orient_faces`): faces are flipped to agree with their neighbours across every
manifold edge (along a spanning tree of the face graph), then every closed component whose signed
volume is negative is flipped whole; an open component keeps the orientation most of its faces
had. A warning says what was changed.

Notation: ``V`` points, ``k`` neighbours, ``F`` faces.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from rfmnet.geometry.topology import undirected_edge_keys

log = logging.getLogger(__name__)

#: a piece's volume test is trusted when |sum a n.(p - c)| >= this * sum a |n.(p - c)|
MIN_VOLUME_RATIO = 0.2
#: edges this far out of both tangent planes (|n . e|) take no part in the local votes
VOTE_MAX_OFF_PLANE = 0.5
VOTE_ROUNDS = 3


def _pairs(neigh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected pairs ``(a [E], b [E])`` of a neighbour table ``[V, k]``."""
    n = len(neigh)
    src = np.repeat(np.arange(n, dtype=np.int64), neigh.shape[1])
    dst = neigh.ravel()
    keep = src != dst
    a, b = np.minimum(src[keep], dst[keep]), np.maximum(src[keep], dst[keep])
    keys = np.unique(a * n + b)
    return keys // n, keys % n


def _spanning_signs(n: int, a, b, w, rel, roots) -> np.ndarray:
    """Signs ``[n]`` (+1 / -1) of nodes along a minimum spanning forest of the graph with edges
    ``(a [E], b [E])`` and weights ``w [E]``, where crossing edge ``e`` multiplies the sign by
    ``rel[e]``; each root (one per component) has sign +1. Pointer jumping: no loop over nodes."""
    n_roots = len(roots)
    va = np.concatenate([a, roots])
    vb = np.concatenate([b, np.full(n_roots, n, dtype=np.int64)])  # a virtual node n
    vw = np.concatenate([w, np.full(n_roots, 1e-6)])
    graph = scipy.sparse.coo_matrix((vw, (va, vb)), shape=(n + 1, n + 1)).tocsr()
    tree = scipy.sparse.csgraph.minimum_spanning_tree(graph)
    _, pred = scipy.sparse.csgraph.breadth_first_order(
        tree, n, directed=False, return_predecessors=True
    )
    pred = pred.astype(np.int64)
    pred[n] = n
    pred[pred < 0] = n
    # rel of the tree edge (child, parent), looked up symmetrically
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * (n + 1) + hi
    order = np.argsort(key)
    child = np.flatnonzero(pred[:n] < n)
    ck = np.minimum(child, pred[child]) * (n + 1) + np.maximum(child, pred[child])
    pos = order[np.searchsorted(key[order], ck)]
    step = np.ones(n + 1)
    step[child] = rel[pos]
    sign, p = step.copy(), pred.copy()
    for _ in range(int(np.ceil(np.log2(n + 1))) + 1):  # O(log depth) rounds
        sign, p = sign * sign[p], p[p]
    return sign[:n]


def _synchronized_signs(n: int, a, b, rel, conf, labels, n_comp) -> np.ndarray:
    """Signs that satisfy the relations best all together (Z2 synchronization, relaxed).

    Minimizes ``sum_e conf_e (s_a rel_e - s_b)^2`` over real ``s`` of unit norm: the eigenvector
    of the smallest eigenvalue of the signed Laplacian ``D - W`` (``W_ab = conf rel``), one per
    connected piece; the signs of its entries are the answer. Every relation votes, so a few wrong
    ones cannot flip a whole part beyond them the way one wrong tree edge does.
    """
    import scipy.sparse.linalg

    sign = np.ones(n)
    for c in range(n_comp):
        idx = np.flatnonzero(labels == c)
        if len(idx) < 3:
            continue
        local = np.full(n, -1, dtype=np.int64)
        local[idx] = np.arange(len(idx))
        keep = labels[a] == c
        la, lb = local[a[keep]], local[b[keep]]
        wk = conf[keep] * rel[keep]
        m = len(idx)
        W = scipy.sparse.coo_matrix((np.r_[wk, wk], (np.r_[la, lb], np.r_[lb, la])), shape=(m, m))
        deg = np.bincount(np.r_[la, lb], weights=np.r_[conf[keep], conf[keep]], minlength=m)
        L = (scipy.sparse.diags(deg + 1e-9) - W).tocsc()
        _, vec = scipy.sparse.linalg.eigsh(L, k=1, sigma=-1e-6 * max(deg.max(), 1e-12), which="LM")
        v = vec[:, 0]
        sign[idx] = np.where(v >= 0, 1.0, -1.0)
    return sign


def _local_votes(points, normals, neigh) -> np.ndarray:
    """Flip points whose in-plane neighbours mostly disagree (``VOTE_ROUNDS`` rounds)."""
    nb = points[neigh] - points[:, None, :]  # [V, k, 3]
    length = np.linalg.norm(nb, axis=2)
    nb = nb / np.where(length > 0, length, 1.0)[..., None]
    off = np.abs(np.einsum("vkc,vc->vk", nb, normals))  # [V, k] out of i's tangent plane
    weight = np.clip(1.0 - off / VOTE_MAX_OFF_PLANE, 0.0, None)  # [V, k]
    for _ in range(VOTE_ROUNDS):
        agree = np.einsum("vkc,vc->vk", normals[neigh], normals)  # [V, k]
        vote = (weight * agree).sum(axis=1)
        flip = vote < -0.2 * weight.sum(axis=1)
        if not flip.any():
            break
        normals = np.where(flip[:, None], -normals, normals)
    return normals


def _edge_relations(points, normals, a, b) -> tuple[np.ndarray, np.ndarray]:
    """How the signs of two neighbours' normals relate, and how sure that is.

    Two rules, each sure in its own geometry: along one sheet (the edge lies in both tangent
    planes) outward normals agree, ``s_b = s_a sign(n_a . n_b)``; across a gap (the edge runs
    along both normals: an arm beside the torso, or the two sides of a thin part) outward normals
    point to opposite sides of the edge, ``sign(n_b . e) = -sign(n_a . e)``. Hoppe's rule alone
    applies the first everywhere, which flips one side of every gap.

    Returns:
        ``(rel [E], confidence [E])``: ``s_b = rel * s_a``; confidence in ``[0, 1]``.
    """
    e = points[b] - points[a]
    length = np.linalg.norm(e, axis=1)
    e = e / np.where(length > 0, length, 1.0)[:, None]
    na_e = np.einsum("ij,ij->i", normals[a], e)
    nb_e = np.einsum("ij,ij->i", normals[b], e)
    dot = np.einsum("ij,ij->i", normals[a], normals[b])
    off = np.maximum(np.abs(na_e), np.abs(nb_e))
    sheet_conf = np.abs(dot) * (1.0 - off)
    gap_conf = np.abs(na_e * nb_e)
    gap = gap_conf > sheet_conf
    rel = np.where(gap, -np.sign(na_e) * np.sign(nb_e), np.sign(dot))
    rel[rel == 0] = 1.0
    return rel, np.where(gap, gap_conf, sheet_conf)


def orient_cloud_normals(
    points: np.ndarray, normals: np.ndarray, neigh: np.ndarray, name: str = "point cloud"
) -> np.ndarray:
    """Consistent, outward orientation of a point cloud's unoriented normals.

    Args:
        points: ``[V, 3]``.
        normals: ``[V, 3]`` unit normals with arbitrary signs.
        neigh: ``[V, k]`` nearest neighbours of every point (nearest first, self excluded).
        name: for the warning about an open or ambiguous piece.

    Returns:
        ``[V, 3]`` oriented unit normals (see the module docstring).
    """
    n = len(points)
    a, b = _pairs(neigh)
    rel, conf = _edge_relations(points, normals, a, b)
    graph = scipy.sparse.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)).tocsr()
    n_comp, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    counts = np.bincount(labels, minlength=n_comp).astype(np.float64)
    centers = (
        np.stack(
            [np.bincount(labels, weights=points[:, c], minlength=n_comp) for c in range(3)], axis=1
        )
        / counts[:, None]
    )  # [n_comp, 3]
    rel_p = points - centers[labels]
    dist = np.linalg.norm(rel_p, axis=1)
    order = np.lexsort((-dist, labels))
    is_first = np.ones(n, dtype=bool)
    is_first[1:] = labels[order][1:] != labels[order][:-1]
    roots = order[is_first]  # [n_comp]: the point farthest from its piece's centroid

    sign = _synchronized_signs(n, a, b, rel, conf, labels, n_comp)
    normals = _local_votes(points, normals * sign[:, None], neigh)

    # the sign of every piece: the divergence theorem where it encloses a volume
    r = np.linalg.norm(points[neigh[:, min(5, neigh.shape[1] - 1)]] - points, axis=1)
    flux = r**2 * np.einsum("ij,ij->i", normals, rel_p)  # r^2 ~ the area a point stands for
    signed = np.bincount(labels, weights=flux, minlength=n_comp)
    total = np.bincount(labels, weights=np.abs(flux), minlength=n_comp)
    trusted = np.abs(signed) >= MIN_VOLUME_RATIO * np.maximum(total, 1e-300)
    far = np.sign(np.einsum("ij,ij->i", normals[roots], rel_p[roots]))
    comp_sign = np.where(trusted, np.sign(signed), far)
    comp_sign[comp_sign == 0] = 1.0
    big = counts >= 0.01 * n
    if (~trusted & big).any():
        log.warning(
            "%s: %d of its %d connected pieces look open or flat (their normals enclose no "
            "volume), so their outward side is a guess (away from the piece's centroid at its "
            "farthest point); a closed, densely sampled surface avoids the guess",
            name,
            int((~trusted & big).sum()),
            n_comp,
        )
    return normals * comp_sign[labels][:, None]


# ---------------------------------------------------------------------------------------------
# mesh faces
# ---------------------------------------------------------------------------------------------


def orient_faces(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Faces wound consistently, outward on closed components.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]`` triangles (non-manifold edges are not used to propagate).

    Returns:
        ``(faces [F, 3], n_flipped)``: the reoriented faces (the same array when nothing changed)
        and how many faces were flipped.
    """
    faces = np.asarray(faces, dtype=np.int64)
    nf = len(faces)
    if nf == 0:
        return faces, 0
    tail = faces.reshape(-1)
    key = undirected_edge_keys(faces, len(verts))
    order = np.argsort(key, kind="stable")
    sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    counts = np.diff(np.r_[starts, len(sk)])
    pair = starts[counts == 2]  # manifold edges: two halfedges
    h1, h2 = order[pair], order[pair + 1]
    f1, f2 = h1 // 3, h2 // 3
    # two faces agree when they run along their shared edge in opposite directions
    rel = np.where(tail[h1] == tail[h2], -1.0, 1.0)
    graph = scipy.sparse.coo_matrix((np.ones(len(f1)), (f1, f2)), shape=(nf, nf)).tocsr()
    n_comp, labels = scipy.sparse.csgraph.connected_components(graph, directed=False)
    roots = np.unique(labels, return_index=True)[1]  # the first face of every component
    sign = _spanning_signs(nf, f1, f2, np.ones(len(f1)), rel, roots)
    # global sign per component: outward (positive signed volume) when closed, else the
    # orientation most of its faces already had
    v = np.asarray(verts, dtype=np.float64)
    vol = np.einsum("ij,ij->i", v[faces[:, 0]], np.cross(v[faces[:, 1]], v[faces[:, 2]])) / 6.0
    boundary = np.zeros(nf, dtype=bool)
    boundary[order[starts[counts == 1]] // 3] = True
    comp_open = np.bincount(labels, weights=boundary, minlength=n_comp) > 0
    comp_vol = np.bincount(labels, weights=sign * vol, minlength=n_comp)
    comp_major = np.bincount(labels, weights=sign, minlength=n_comp)
    comp_sign = np.where(comp_open, np.sign(comp_major), np.sign(comp_vol))
    comp_sign[comp_sign == 0] = 1.0
    sign = sign * comp_sign[labels]
    flipped = sign < 0
    if not flipped.any():
        return faces, 0
    out = faces.copy()
    out[flipped] = out[flipped][:, ::-1]
    return out, int(flipped.sum())
