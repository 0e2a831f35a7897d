"""Which geom pairs MuJoCo's collision detection tests in a compiled model.

``mj_collision`` narrows the ``ngeom (ngeom - 1) / 2`` geom pairs down in stages; the static ones depend only on
the model (and the geoms' current ``geom_contype`` / ``geom_conaffinity``, which the scene rewrites per episode):

1. *bitmask*: geoms ``a`` and ``b`` may touch only if ``(contype_a & conaffinity_b) | (contype_b & conaffinity_a)``
   is non-zero; the same test runs first on the bodies' OR of their geoms' masks;
2. *weld*: no pair inside one weld group (bodies joined without a joint move as one), none between two
   joint-less bodies (no force could act), and, unless ``mjDSBL_FILTERPARENT`` is set, none between a weld group
   and its parent's (a link never collides with the link it hangs from);
3. *exclude*: no pair between two bodies listed in ``<contact><exclude>`` (``model.exclude_signature`` holds
   ``(b1 << 16) + b2``, ``b1 < b2``).

:func:`candidate_geom_pairs` applies these. The dynamic stages follow at every physics step: the broadphase (sweep and
prune over the bodies' bounding boxes; the world body and other static planes skip it, they are paired with every
body) and the bounding-sphere test, which drops a pair when ``|p_a - p_b| > r_a + r_b + margin + gap`` (for a plane:
when the other geom's centre is farther than ``r_b + margin + gap`` above it). What survives runs its narrowphase
collision function. :func:`sphere_filtered_pairs` applies the sphere test to the tested pairs at one state: an upper
bound of the narrowphase calls of that step (the broadphase only removes more).
"""

from __future__ import annotations

import mujoco
import numpy as np


def _bodies_may_collide(model: mujoco.MjModel, b1: int, b2: int) -> bool:
    """MuJoCo's body-pair filter (weld, joint-less and parent rules); see the module doc, stage 2."""
    weld1, weld2 = model.body_weldid[b1], model.body_weldid[b2]
    if weld1 == weld2:
        return False
    if model.body_dofnum[weld1] == 0 and model.body_dofnum[weld2] == 0:
        return False
    filter_parent = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    if filter_parent and weld1 != 0 and weld2 != 0:
        parent1 = model.body_weldid[model.body_parentid[weld1]]
        parent2 = model.body_weldid[model.body_parentid[weld2]]
        if weld1 == parent2 or weld2 == parent1:
            return False
    return True


def _compatible(contype1: int, conaffinity1: int, contype2: int, conaffinity2: int) -> bool:
    return bool((contype1 & conaffinity2) or (contype2 & conaffinity1))


def _filtered_pairs(model: mujoco.MjModel) -> tuple[set[tuple[int, int]], set[tuple[int, int]]]:
    """Geom pairs ``(g1, g2)``, ``g1 < g2``, past the bitmask and weld filters: those not excluded, those excluded."""
    contype, conaffinity, body = model.geom_contype, model.geom_conaffinity, model.geom_bodyid
    excluded_bodies = {int(s) for s in model.exclude_signature}
    body_mask = {}
    for b in range(model.nbody):
        geoms = range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
        body_mask[b] = (int(np.bitwise_or.reduce(contype[geoms], initial=0)),
                        int(np.bitwise_or.reduce(conaffinity[geoms], initial=0)))
    tested, excluded = set(), set()
    for g1 in range(model.ngeom):
        for g2 in range(g1 + 1, model.ngeom):
            b1, b2 = sorted((int(body[g1]), int(body[g2])))
            if (_compatible(contype[g1], conaffinity[g1], contype[g2], conaffinity[g2])
                    and _compatible(*body_mask[b1], *body_mask[b2])
                    and _compatible(model.body_contype[b1], model.body_conaffinity[b1],
                                    model.body_contype[b2], model.body_conaffinity[b2])
                    and _bodies_may_collide(model, b1, b2)):
                (excluded if (b1 << 16) + b2 in excluded_bodies else tested).add((g1, g2))
    return tested, excluded


def candidate_geom_pairs(model: mujoco.MjModel) -> set[tuple[int, int]]:
    """Geom pairs ``(g1, g2)``, ``g1 < g2``, that pass the bitmask, weld and exclude filters (module doc)."""
    return _filtered_pairs(model)[0]


def excluded_geom_pairs(model: mujoco.MjModel) -> set[tuple[int, int]]:
    """Geom pairs that pass the bitmask and weld filters but that an ``<exclude>`` entry removes."""
    return _filtered_pairs(model)[1]


def sphere_filtered_pairs(model: mujoco.MjModel, data: mujoco.MjData,
                          pairs: set[tuple[int, int]]) -> set[tuple[int, int]]:
    """The ``pairs`` that pass the bounding-sphere test at ``data``'s geom poses (module doc)."""
    kept = set()
    for g1, g2 in pairs:
        bound = max(model.geom_margin[g1], model.geom_margin[g2]) + max(model.geom_gap[g1], model.geom_gap[g2])
        r1, r2 = model.geom_rbound[g1], model.geom_rbound[g2]
        if r1 > 0 and r2 > 0:
            if np.linalg.norm(data.geom_xpos[g1] - data.geom_xpos[g2]) > r1 + r2 + bound:
                continue
        elif any(_above_plane(model, data, plane, other, bound) for plane, other in ((g1, g2), (g2, g1))):
            continue
        kept.add((g1, g2))
    return kept


def _above_plane(model: mujoco.MjModel, data: mujoco.MjData, plane: int, other: int, bound: float) -> bool:
    """Whether ``plane`` is a plane and ``other``'s bounding sphere lies more than ``bound`` above it."""
    if model.geom_type[plane] != mujoco.mjtGeom.mjGEOM_PLANE or model.geom_rbound[other] <= 0:
        return False
    normal = data.geom_xmat[plane].reshape(3, 3)[:, 2]
    return (data.geom_xpos[other] - data.geom_xpos[plane]) @ normal > bound + model.geom_rbound[other]


def pair_names(model: mujoco.MjModel, pairs: set[tuple[int, int]]) -> list[tuple[str, str]]:
    """``pairs`` as sorted ``(name, name)`` tuples (each pair's names in geom order)."""
    return sorted((model.geom(g1).name, model.geom(g2).name) for g1, g2 in pairs)
