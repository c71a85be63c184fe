"""Weights one demonstration cannot identify, and a prior for them.

A feature that is zero in the demonstration and in every sampled trajectory (e.g. an obstacle
that neither the demonstration nor any OC sample came near: the features are exactly zero
beyond their activation margin) has A_gi = Phi_{i,d} - Phi*_d = 0 for every sample, so its
weight does not enter eq. 'delta_w_reg' nor the merits m1 (eq. 'm1') and m2 (eq. 'm2'): every
value of it is equally likely. MO-IRL leaves it at w0 = 0.01, ~1e-4 of the largest learned
weight, so the learned cost ignores that obstacle and rollouts from other starts (or in a
changed scene) go through it.

The prior here breaks that tie: an unidentified feature gets the largest weight learned for
an identified feature of its family (features of the same kind, e.g. all running obstacle
features), i.e. "an obstacle the demonstration never needed is as important as the most
important one it did". The likelihood is unchanged by it, so the learner can apply it before
every OC solve.
"""

from __future__ import annotations

from collections.abc import Sequence

from moirl_ros.core.errors import InvalidOptionsError, InvalidWeightsError
import numpy as np


def feature_family(name: str) -> str:
    """Return the family of a feature name: its phase and the kind before the first '_'.

    'running/obstacle_iiwa_link_4_pillar' -> 'running/obstacle', 'terminal/obstacle_0' ->
    'terminal/obstacle', 'running/goal' -> 'running/goal'. Phases stay apart: running
    features are integrated over dt (eq. 'feat'), terminal ones are not, so their weights
    are not on one scale.
    """
    phase, _, short = name.rpartition('/')
    kind = short.split('_', 1)[0]
    return f'{phase}/{kind}' if phase else kind


def feature_families(names: Sequence[str]) -> dict[str, np.ndarray]:
    """Families with at least two members.

    Args:
        names: (n,) feature names in the order of w.

    Returns:
        family name -> (k,) indices into w, k >= 2.
    """
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        groups.setdefault(feature_family(name), []).append(i)
    return {f: np.array(idx) for f, idx in groups.items() if len(idx) >= 2}


def fill_unidentified(weights: np.ndarray, identified: np.ndarray,
                      families: dict[str, np.ndarray]) -> np.ndarray:
    """Give each unidentified feature the largest identified weight of its family.

    Args:
        weights: (n,) weights.
        identified: (n,) bool, True where the demonstration or a sample activated the
            feature (a nonzero value).
        families: from :func:`feature_families`.

    Returns:
        (n,) new weights; families with no identified member are left unchanged.
    """
    w = np.array(weights, dtype=float)
    identified = np.asarray(identified, dtype=bool)
    for idx in families.values():
        known = idx[identified[idx]]
        unknown = idx[~identified[idx]]
        if known.size and unknown.size:
            w[unknown] = w[known].max()
    return w


def transfer_weights(weights, source_names: Sequence[str], target_names: Sequence[str], *,
                     unmatched: str = 'family_max') -> np.ndarray:
    """Weights learned in one scene, for the features of another (a changed environment).

    A target feature with a source feature of the same name takes its weight. The others
    (e.g. obstacle pairs of boxes the source scene does not have) take, with
    ``unmatched='family_max'``, the largest source weight of their family (the prior of
    this module: the learned weight of one obstacle pair says nothing about which new box
    matters, the largest says how much an obstacle matters); with ``'index'``, the source
    weight at the same position (pairs matched by the order of the boxes).

    Args:
        weights: (n_source,) learned weights.
        source_names: (n_source,) their feature names.
        target_names: (n_target,) feature names of the target scene.
        unmatched: 'family_max' or 'index'.

    Returns:
        (n_target,) weights.

    Raises:
        InvalidWeightsError: shapes do not match, a target feature has no source feature
            of its name or family, or 'index' and the lengths differ.
        InvalidOptionsError: unknown ``unmatched``.
    """
    w = np.asarray(weights, dtype=float).reshape(-1)
    source_names, target_names = list(source_names), list(target_names)
    if w.shape != (len(source_names),):
        raise InvalidWeightsError(f'{w.size} weights for {len(source_names)} source features')
    if unmatched not in ('family_max', 'index'):
        raise InvalidOptionsError(f"unmatched must be 'family_max' or 'index', not "
                                  f'{unmatched!r}')
    if unmatched == 'index' and len(source_names) != len(target_names):
        raise InvalidWeightsError(f"'index' needs equal feature counts: "
                                  f'{len(source_names)} vs {len(target_names)}')
    by_name = dict(zip(source_names, w))
    family_max: dict[str, float] = {}
    for name, wi in zip(source_names, w):
        f = feature_family(name)
        family_max[f] = max(family_max.get(f, 0.0), float(wi))
    out = np.empty(len(target_names))
    for i, name in enumerate(target_names):
        if name in by_name:
            out[i] = by_name[name]
        elif unmatched == 'index':
            out[i] = w[i]
        elif feature_family(name) in family_max:
            out[i] = family_max[feature_family(name)]
        else:
            raise InvalidWeightsError(f'target feature {name!r} has no source feature of its '
                                      f'name or family')
    return out
