"""Pokes that check a planned grasp (fistd.agents.grasp_check, the ``check`` aim of
fistd.agents.aim): the targets lie on the open fingers' outer faces (the Rust gripper's own
collision test says so), the poke line goes through them, each is poked once, and the aim falls
back to spread's poke when there is nothing to check."""

import fistd  # noqa: F401
import gymnasium as gym
import numpy as np
import pytest
from fistd import _core, objects
from fistd import grasp as fg
from fistd.agents.aim import CENTRE, CHECK, AimSchedule, SpreadAim, aimed_poke, vec_spread_aim
from fistd.agents.grasp_check import FINGER_SHARES, GRASPS_CHECKED, FingerCheck, finger_targets
from fistd.disambiguate import poke_lines
from fistd.policies import SpreadPokes, poke_action

KW = dict(
    objects=["024_bowl"], reward={"grasp": 1.0}, grasp_source="raw", max_touches=32, observe_variance=False
)


def tiny_cube(half: float = 5e-4) -> objects.Mesh:
    """A cube of side ``2 half`` (m): a speck for the gripper's collision test."""
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * half
    f = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]  # fmt: skip
    return objects.from_arrays(v, np.array(f, dtype=np.int64), mass=0.001, name="probe cube")


def at(p: np.ndarray) -> list[float]:
    return [*map(float, p), 0.0, 0.0, 0.0, 1.0]


def _rot(pose) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(pose)[3:]).as_matrix()


@pytest.mark.parametrize("seed, opening", [(0, 0.3), (1, 0.8), (2, 0.05)])
def test_the_targets_lie_inside_the_open_fingers(seed, opening):
    q = np.random.default_rng(seed).normal(size=4)
    pose = np.r_[np.random.default_rng(seed + 1).normal(scale=0.05, size=3), q / np.linalg.norm(q)]
    g = fg.Grasp(pose.tolist(), opening)
    speck = tiny_cube()
    rot = _rot(pose)
    targets = list(finger_targets(g))
    assert len(targets) == 2 * len(FINGER_SHARES)
    assert sum(side @ rot[:, 1] > 0 for side, _ in targets) == len(FINGER_SHARES)  # both fingers
    width = _core.gripper_defaults()["finger_width"]
    for side, target in targets:
        assert abs(abs(side @ rot[:, 1]) - 1) < 1e-9  # the poke comes along the closing axis
        # the Rust gripper's collision test: a speck at the target is inside the open gripper, one
        # beyond the finger's width (along the pivot axis) or 2 cm out along the side is not
        assert fg.collides(speck, at(target), g)
        assert not fg.collides(speck, at(target + width * rot[:, 2]), g)
        assert not fg.collides(speck, at(target + 0.02 * side), g)


def cloud_obs(n: int, radius: float = 0.2) -> dict:
    """An observation (workspace units) of ``n`` points sampled on the mug, at the centre."""
    pts, nrm = fg.model_cloud("025_mug", [0, 0, 0, 0, 0, 0, 1], n=n, seed=3)
    return {"points": pts / radius, "normals": nrm, "mask": np.ones(n)}


def test_each_poke_goes_through_a_finger_target_of_the_current_plan_once():
    radius, obs = 0.2, cloud_obs(60)
    m = obs["mask"] > 0.5
    best = fg.detect(obs["points"][m] * radius, obs["normals"][m])[:GRASPS_CHECKED]
    expected = [(side, t / radius) for g in best for side, t in finger_targets(g)]
    check = FingerCheck(radius)
    poked = []
    while (a := check.poke(obs)) is not None:
        start, d, _ = (x[0] for x in poke_lines(a, 1.0))
        poked.append((start, d))
        assert len(poked) <= len(expected)
    assert 0 < len(poked)
    # every target within the aim disc's reach is poked, once; grasps that share a finger share it
    lines = {tuple(np.round(np.r_[side, t - (t @ side) * side], 4)) for side, t in expected}
    reachable = [x for x in lines if np.linalg.norm(x[3:]) <= 0.8]
    assert len(poked) == len(reachable)
    for side, t in expected:
        if np.linalg.norm(t - (t @ side) * side) <= 0.8:
            assert min(_line_distance(t, s, d) for s, d in poked) < 1e-4
    check.reset()  # a new episode checks again
    assert check.poke(obs) is not None


def _line_distance(p, start, d):
    off = p - start
    return float(np.linalg.norm(off - (off @ d) * d))


def test_with_fewer_contacts_than_detection_takes_the_check_aim_is_spreads_poke():
    obs = cloud_obs(_core.GRASP_MIN_POINTS - 1)
    assert FingerCheck(0.2).poke(obs) is None
    side = np.array([0.0, 0.6, 0.8])
    np.testing.assert_array_equal(aimed_poke(side, obs, CHECK, FingerCheck(0.2)), poke_action(side))
    s = AimSchedule(8, FingerCheck(0.2))
    s.start(np.random.default_rng(4))
    spread = SpreadPokes(8, seed=4)
    for _ in range(8):
        np.testing.assert_allclose(s.decode(CHECK, obs), spread(None), atol=1e-7)


def test_bad_settings_are_refused_with_what_is_valid():
    with pytest.raises(ValueError, match="positive number of metres"):
        FingerCheck(0.0)
    with pytest.raises(ValueError, match="needs the episode's FingerCheck"):
        aimed_poke(np.array([1.0, 0.0, 0.0]), cloud_obs(20), CHECK)
    env = gym.make("fistd/TactileExplore-v0", **KW)
    with pytest.raises(ValueError, match="n_aims is 2 .* or 3"):
        SpreadAim(env, n_aims=4)
    two = SpreadAim(env)
    two.reset(seed=0)
    with pytest.raises(ValueError, match=r"0 \(centre\), 1 \(contacts\); got 2"):
        two.step(CHECK)


def test_checking_late_in_a_bowl_episode_changes_only_the_checked_pokes():
    env = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), schedule_seed=7, n_aims=3)
    ref = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), schedule_seed=7, n_aims=3)
    assert env.action_space == gym.spaces.Discrete(3)
    obs, _ = env.reset(seed=11)
    ref_obs, _ = ref.reset(seed=11)
    for _ in range(24):
        obs, *_ = env.step(CENTRE)
        ref_obs, *_ = ref.step(CENTRE)
    np.testing.assert_array_equal(obs["points"], ref_obs["points"])
    moved = 0
    for _ in range(8):
        obs, r, term, trunc, info = env.step(CHECK)
        ref_obs, r_ref, *_ = ref.step(CENTRE)
        moved += not np.array_equal(obs["points"], ref_obs["points"])
    assert (term or trunc) and moved > 0
    assert info["grasp_attempt"] is not None


def test_the_vec_form_offers_the_check_aim():
    from fistd.agents.sb3 import make_sb3_vec_env

    venv = vec_spread_aim(make_sb3_vec_env(2, seed=0, **KW), seed=0, n_aims=3)
    assert venv.action_space == gym.spaces.Discrete(3)
    venv.reset()
    for _ in range(32):
        obs, rewards, dones, infos = venv.step(np.array([CHECK, CENTRE]))
    assert dones.all()


def test_naming_the_aims_offers_centre_and_check_alone():
    """``aims=("centre", "check")``: action 1 is the check, the same poke as action 2 of the
    three-aim env, on the same episode; bad names are refused with what is valid."""
    two = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), schedule_seed=7, aims=("centre", "check"))
    three = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), schedule_seed=7, n_aims=3)
    assert two.action_space == gym.spaces.Discrete(2)
    a, _ = two.reset(seed=11)
    b, _ = three.reset(seed=11)
    for k in range(32):
        late = k >= 24
        a, *_ = two.step(1 if late else 0)
        b, *_ = three.step(CHECK if late else CENTRE)
        np.testing.assert_array_equal(a["points"], b["points"])
    with pytest.raises(ValueError, match=r"0 \(centre\), 1 \(check\); got 2"):
        two.step(2)
    env = gym.make("fistd/TactileExplore-v0", **KW)
    for bad in (("check", "centre"), ("centre", "centre"), ("centre", "aim"), ("centre",)):
        with pytest.raises(ValueError, match="'centre' first"):
            SpreadAim(env, aims=bad)
    from fistd.agents.sb3 import make_sb3_vec_env

    venv = vec_spread_aim(make_sb3_vec_env(2, seed=0, **KW), seed=0, aims=["centre", "check"])
    assert venv.action_space == gym.spaces.Discrete(2)
    venv.close()


def test_a_latched_check_is_kept_for_the_rest_of_the_episode():
    """``latch=True``: one check at poke 24, then centre actions, senses exactly what checking at
    every poke from 24 on senses; the next episode starts unlatched; without the check aim among
    the aims a latch is refused."""
    kw = dict(schedule_seed=7, aims=("centre", "check"))
    latched = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), latch=True, **kw)
    always = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), **kw)
    once = SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), **kw)  # the same actions, unlatched
    a, _ = latched.reset(seed=11)
    b, _ = always.reset(seed=11)
    c, _ = once.reset(seed=11)
    for k in range(32):
        a, *_ = latched.step(1 if k == 24 else 0)
        b, *_ = always.step(1 if k >= 24 else 0)
        c, *_ = once.step(1 if k == 24 else 0)
        np.testing.assert_array_equal(a["points"], b["points"])
    assert latched.schedule.latched
    assert not np.array_equal(c["points"], b["points"])  # so the later checks did sense something
    latched.reset(seed=12)
    assert not latched.schedule.latched
    with pytest.raises(ValueError, match="needs the check among the aims"):
        SpreadAim(gym.make("fistd/TactileExplore-v0", **KW), latch=True)
