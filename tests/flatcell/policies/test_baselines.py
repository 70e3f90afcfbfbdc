"""The built-in baselines on real perceptions: `random` draws a seeded uniform pair of candidates;
`wrinkle` pulls across the strongest wrinkle (or across the cloth's short axis when there is none)
as its docstring promises; `make_policy` builds them by name."""

from __future__ import annotations

from collections import Counter

import cv2
import numpy as np
import pytest

from flatcell.cell import Action
from flatcell.perception import Perception, perceive
from flatcell.policies import Policy, make_policy
from flatcell.policies.random_pair import RandomPair
from flatcell.policies.wrinkle import WrinkleBaseline, ridge_strength
from flatcell.synth import synth_fabric

SPACING = 12  # perceive's default grid


def is_candidate(points: np.ndarray, point: tuple[float, float]) -> bool:
    return bool((np.abs(points - np.array(point)).sum(axis=1) == 0).any())


def check_sides(seen: Perception, action: Action) -> None:
    assert is_candidate(seen.candidates.left, action.left)
    assert is_candidate(seen.candidates.right, action.right)


@pytest.fixture(scope="module")
def seen() -> Perception:
    return perceive(synth_fabric(11).image, full_area_px=16_384)


# ---- random -----------------------------------------------------------------------------------

def test_random_takes_a_left_and_a_right_candidate(seen: Perception) -> None:
    policy = RandomPair()
    for seed in range(50):
        check_sides(seen, policy.act(seen, np.random.default_rng(seed)))


def test_random_is_repeatable_by_seed(seen: Perception) -> None:
    first = [RandomPair().act(seen, np.random.default_rng(seed)) for seed in range(20)]
    again = [RandomPair().act(seen, np.random.default_rng(seed)) for seed in range(20)]
    assert first == again
    assert len(set(first)) >= 18  # different seeds, different pairs (bar the odd collision)
    assert first[0] != first[1]


def test_random_draws_every_candidate_about_equally(seen: Perception) -> None:
    rng = np.random.default_rng(0)
    policy = RandomPair()
    draws = [policy.act(seen, rng) for _ in range(4000)]
    for side, points in (("left", seen.candidates.left), ("right", seen.candidates.right)):
        counts = Counter(getattr(a, side) for a in draws)
        assert set(counts) == {(float(x), float(y)) for x, y in points}  # every one, nothing else
        expected = len(draws) / len(points)
        assert max(counts.values()) < 1.6 * expected and min(counts.values()) > 0.4 * expected


# ---- wrinkle ----------------------------------------------------------------------------------

YY, XX = np.mgrid[0:256, 0:256].astype(np.float32)
SQUARE = (slice(48, 208), slice(48, 208))  # a 160 × 160 flat cloth, centroid (127.5, 127.5)


def cloth_with_a_fold(centre: tuple[float, float], angle_deg: float, *, noise: float,
                      seed: int = 0) -> np.ndarray:
    """The flat square cloth with one dark fold: a Gaussian valley 80 px long, 2 px wide and 80
    grey levels deep, through ``centre`` along ``angle_deg`` (image axes, x right, y down), plus
    the camera noise `flatcell.synth` uses."""
    t = np.deg2rad(angle_deg)
    across = -(XX - centre[0]) * np.sin(t) + (YY - centre[1]) * np.cos(t)
    along = (XX - centre[0]) * np.cos(t) + (YY - centre[1]) * np.sin(t)
    fold = 80 * np.exp(-across**2 / 8.0) * np.exp(-np.maximum(np.abs(along) - 40, 0) ** 2 / 18.0)
    grey = np.zeros((256, 256), np.float32)
    grey[SQUARE] = 220 - fold[SQUARE]
    grey += np.random.default_rng(seed).normal(0.0, noise, grey.shape)
    return np.repeat(np.clip(grey, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def docstring_goals(seen: Perception, centre: np.ndarray, across: np.ndarray,
                    spread: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Step 3: through the centre along ``across``, each spread·√area away; left one first."""
    offset = spread * np.sqrt(seen.segmentation.area_px)
    a, b = centre - offset * across, centre + offset * across
    return (a, b) if a[0] <= b[0] else (b, a)


def assert_near_goals(action: Action, goals: tuple[np.ndarray, np.ndarray]) -> None:
    # The goals lie on the cloth and on their arm's side, so snapping moves each by at most
    # half a grid diagonal.
    for point, goal in zip((action.left, action.right), goals, strict=True):
        assert np.linalg.norm(np.array(point) - goal) <= SPACING / np.sqrt(2) + 1e-6, (point, goal)


# Folds whose pull points land on the cloth, well clear of the centre band.
FOLDS = [((128.0, 128.0), 90.0), ((115.0, 140.0), 60.0), ((140.0, 115.0), 120.0),
         ((120.0, 125.0), 75.0)]


# The two tests below held version 1's outline bug: `ridge_strength` eroded the mask by 3 px
# (7×7) while the σ = 2 Hessian of the dark-to-bright outline is still strong 3–5 px inside it,
# so that ring outweighed a real fold under camera noise and was found on an evenly lit cloth.
@pytest.mark.parametrize(("centre", "angle"), FOLDS)
def test_wrinkle_pulls_across_the_fold_under_camera_noise(centre: tuple[float, float],
                                                          angle: float) -> None:
    seen = perceive(cloth_with_a_fold(centre, angle, noise=3.0), full_area_px=25_600)
    t = np.deg2rad(angle)
    across = np.array([-np.sin(t), np.cos(t)])  # perpendicular to the fold
    action = WrinkleBaseline().act(seen, np.random.default_rng(0))
    check_sides(seen, action)
    assert_near_goals(action, docstring_goals(seen, np.array(centre), across))


def test_wrinkle_finds_a_fold_on_a_clean_image() -> None:
    centre, angle = (115.0, 140.0), 60.0
    seen = perceive(cloth_with_a_fold(centre, angle, noise=0.0), full_area_px=25_600)
    found = WrinkleBaseline().largest_wrinkle(seen)
    assert found is not None
    where, direction = found
    assert where == pytest.approx(centre, abs=2.0)
    t = np.deg2rad(angle)
    assert abs(float(direction @ np.array([np.cos(t), np.sin(t)]))) > np.cos(np.deg2rad(5))
    action = WrinkleBaseline().act(seen, np.random.default_rng(0))
    check_sides(seen, action)
    assert_near_goals(action, docstring_goals(seen, np.array(centre),
                                              np.array([-np.sin(t), np.cos(t)])))


@pytest.mark.parametrize(("rows", "cols", "across"), [
    (slice(88, 168), slice(48, 208), (0.0, 1.0)),  # wide cloth: pull up–down
    (slice(48, 208), slice(88, 168), (1.0, 0.0)),  # tall cloth: pull left–right
])
def test_without_a_wrinkle_it_pulls_across_the_short_axis(rows: slice, cols: slice,
                                                          across: tuple[float, float]) -> None:
    img = np.zeros((256, 256, 3), np.uint8)
    img[rows, cols] = 220  # flat, evenly lit: no shading to read a wrinkle from
    seen = perceive(img, full_area_px=25_600)
    action = WrinkleBaseline().act(seen, np.random.default_rng(0))
    check_sides(seen, action)
    centroid = np.array(seen.segmentation.centroid)
    left_goal, right_goal = docstring_goals(seen, centroid, np.array(across))
    if across[0] == 0.0:  # both goals on the centre line: each arm snaps to its side of the band
        dx, dy = np.subtract(action.right, action.left)
        assert abs(dy) > 2 * abs(dx)  # the pull runs across the short (vertical) axis
        assert min(action.left[1], action.right[1]) < centroid[1] < max(action.left[1],
                                                                         action.right[1])
        assert (np.array([action.left[1], action.right[1]]) - centroid[1]) == pytest.approx(
            [left_goal[1] - centroid[1], right_goal[1] - centroid[1]], abs=SPACING / 2)
    else:
        assert_near_goals(action, (left_goal, right_goal))


@pytest.mark.parametrize("seed", [0, 3, 8])
def test_wrinkle_is_deterministic_and_takes_candidates_of_each_side(seed: int) -> None:
    seen = perceive(synth_fabric(seed).image, full_area_px=16_384)
    actions = {WrinkleBaseline().act(seen, np.random.default_rng(r)) for r in range(3)}
    assert len(actions) == 1  # the image decides, not the rng
    check_sides(seen, actions.pop())


def test_spread_sets_how_far_apart_the_points_go() -> None:
    seen = perceive(cloth_with_a_fold((128.0, 128.0), 90.0, noise=0.0), full_area_px=25_600)
    near = WrinkleBaseline(spread=0.15).act(seen, np.random.default_rng(0))
    far = WrinkleBaseline(spread=0.35).act(seen, np.random.default_rng(0))
    side = np.sqrt(seen.segmentation.area_px)
    assert gap(near) == pytest.approx(2 * 0.15 * side, abs=SPACING)
    assert gap(far) == pytest.approx(2 * 0.35 * side, abs=SPACING)


def test_an_evenly_lit_cloth_has_no_ridge_at_all() -> None:
    """The outline's step is outside what `ridge_strength` looks at, whatever the cloth's
    shape: nothing is left inside an evenly lit cloth to be taken for a wrinkle."""
    img = np.zeros((256, 256, 3), np.uint8)
    cv2.ellipse(img, (128, 128), (90, 60), 30, 0, 360, (220, 220, 220), -1)
    seen = perceive(img, full_area_px=25_600)
    gray = cv2.cvtColor(seen.image, cv2.COLOR_RGB2GRAY)
    assert ridge_strength(gray, seen.segmentation.mask).max() < WrinkleBaseline().min_strength
    assert WrinkleBaseline().largest_wrinkle(seen) is None


def gap(action: Action) -> float:
    return float(np.linalg.norm(np.subtract(action.right, action.left)))


# ---- the registry -----------------------------------------------------------------------------

@pytest.mark.parametrize(("name", "cls"), [("random", RandomPair), ("wrinkle", WrinkleBaseline)])
def test_make_policy_by_name(name: str, cls: type[Policy]) -> None:
    policy = make_policy(name)
    assert isinstance(policy, cls)
    assert policy.name == name and policy.version


def test_make_policy_passes_options() -> None:
    policy = make_policy("wrinkle", spread=0.2)
    assert isinstance(policy, WrinkleBaseline) and policy.spread == 0.2


def test_an_unknown_policy_names_the_choices() -> None:
    with pytest.raises(ValueError, match=r"unknown policy 'magic'; choose from \[") as info:
        make_policy("magic")
    assert "'random'" in str(info.value) and "'wrinkle'" in str(info.value)
