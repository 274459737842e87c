"""Tests of voxbench.scan.influence: the pull of the voxels holding actor points on a D2D step."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from test_registration_rebin import box, moving_car_pair, scan_pair
from voxbench.scan.influence import actor_influence
from voxbench.scan.frames import register_scan_pair

CAR_POINTS = len(box([7.0, 3.5, -1.7 + 0.75], [4.5, 1.8, 1.5], 0.0))  # moving_car_pair's car: its last points


def with_actors(pair, n_static_ref: int, n_static_new: int):
    """The pair with ``key_scan.actor`` / ``new_scan.actor``: -1 for the first points, 0 (the car) for the rest."""
    actor_ref = np.where(np.arange(len(pair.points_ref)) < n_static_ref, -1, 0)
    actor_new = np.where(np.arange(len(pair.points_new)) < n_static_new, -1, 0)
    return SimpleNamespace(
        **vars(pair), key_scan=SimpleNamespace(actor=actor_ref), new_scan=SimpleNamespace(actor=actor_new)
    )


def test_at_the_truth_the_step_is_the_moving_cars_pull():
    pair, car_voxels = moving_car_pair()  # the car moved 0.6 m to +y between the scans
    n_static = len(pair.points_ref) - CAR_POINTS
    inf = actor_influence(with_actors(pair, n_static, n_static))
    assert inf.actor.any() and not inf.actor.all()
    assert np.isin(inf.voxels[inf.actor], car_voxels).all()
    assert inf.actor_pull_m[1] < -0.005  # dragged toward the car's new place: the new scan shifted by -y
    assert np.allclose(inf.step_m, inf.influence_m.sum(axis=0))
    assert abs(inf.step_m[1] - inf.actor_pull_m[1]) < 0.002  # static voxels agree with the truth
    assert 0 < inf.information_share[1] < 1
    # and the plain solve ends on that side of the truth
    _, err = register_scan_pair(pair)
    assert err.lateral_m < -0.005


def test_without_actors_there_is_no_share_and_no_pull():
    pair = scan_pair(2)
    n_ref, n_new = len(pair.points_ref), len(pair.points_new)
    inf = actor_influence(with_actors(pair, n_ref, n_new))
    assert not inf.actor.any() and inf.forward_information_share == 0.0
    assert np.allclose(inf.actor_pull_m, 0.0) and np.abs(inf.step_m[:3]).max() < 0.003


def test_bad_inputs_are_named():
    pair = scan_pair(2)
    with pytest.raises(ValueError, match="key_scan.actor has 3 rows"):
        actor_influence(
            SimpleNamespace(
                **vars(pair),
                key_scan=SimpleNamespace(actor=np.zeros(3)),
                new_scan=SimpleNamespace(actor=np.zeros(len(pair.points_new))),
            )
        )
    good = with_actors(pair, len(pair.points_ref), len(pair.points_new))
    with pytest.raises(ValueError, match="finite"):
        actor_influence(good, T=np.full((4, 4), np.nan))


def test_when_every_voxel_holds_an_actor_it_holds_all_the_information_and_all_the_pull():
    pair, _ = moving_car_pair()
    inf = actor_influence(with_actors(pair, 0, 0))  # every point an actor's
    assert inf.actor.all()
    assert np.allclose(inf.information_share, 1.0) and inf.forward_information_share == pytest.approx(1.0)
    assert np.allclose(inf.actor_pull_m, inf.step_m)
