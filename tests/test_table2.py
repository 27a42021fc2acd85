"""``fistd table2``'s exploration options: ``--noise``, ``--policy`` and ``--movable`` reach the env,
repeat per seed and leave the full-model row alone; bad combinations are refused."""

import numpy as np
import pytest
from fistd import table2


def test_env_kwargs_map_the_options():
    assert table2.env_kwargs("025_mug", 64) == {"object_id": "025_mug", "max_touches": 64}
    kw = table2.env_kwargs("025_mug", 32, table=True, noise=[0.002, 10.0], policy="strokes", movable=True)
    assert kw == {
        "object_id": "025_mug",
        "max_touches": 32,
        "table": True,
        "contact_noise": (0.002, 10.0),
        "action_mode": "move",
        "movable": True,
    }
    with pytest.raises(ValueError, match="movable needs table"):
        table2.env_kwargs("025_mug", 8, movable=True)


def test_noise_reaches_the_cloud_and_repeats_per_seed():
    exact, pose, _ = table2.clouds("025_mug", 12, seed=3)
    a, pose_a, _ = table2.clouds("025_mug", 12, seed=3, noise=(0.002, 10.0))
    b, _, _ = table2.clouds("025_mug", 12, seed=3, noise=(0.002, 10.0))
    np.testing.assert_array_equal(pose, pose_a)  # the same episode ...
    for k in ("points", "normals"):
        np.testing.assert_array_equal(a[k], b[k])  # ... repeated exactly per seed
    assert a["points"].shape == exact["points"].shape
    offsets = np.linalg.norm(a["points"] - exact["points"], axis=1)
    assert 0.0 < np.median(offsets) < 0.01  # moved by about sqrt(3) * 2 mm, not more
    tilt = np.degrees(np.arccos(np.clip(np.sum(a["normals"] * exact["normals"], axis=1), -1, 1)))
    assert 1.0 < np.median(tilt) < 30.0
    c, _, _ = table2.clouds("025_mug", 12, seed=4, noise=(0.002, 10.0))
    assert not np.array_equal(c["points"][: len(a["points"])], a["points"][: len(c["points"])])


def test_a_sensor_model_name_reaches_the_env():
    assert table2.env_kwargs("025_mug", 8, noise="insight")["contact_noise"] == "insight"
    a, _, _ = table2.clouds("025_mug", 8, seed=3, noise="insight")
    b, _, _ = table2.clouds("025_mug", 8, seed=3, noise=(0.0004, 5.0, 0.0))
    np.testing.assert_array_equal(a["points"], b["points"])


def test_policy_changes_the_exploration():
    spread, _, _ = table2.clouds("025_mug", 12, seed=0)
    one_side, _, _ = table2.clouds("025_mug", 12, seed=0, policy="one-side")
    strokes, _, _ = table2.clouds("025_mug", 24, seed=0, policy="strokes")
    assert len(spread["points"]) and len(one_side["points"]) and len(strokes["points"])
    assert not np.array_equal(spread["points"][:5], one_side["points"][:5])


def test_noise_leaves_the_full_model_row_alone():
    exact = table2.run(pokes=16, seed=0, max_trials=3, progress=False, letters="A")
    noisy = table2.run(pokes=16, seed=0, max_trials=3, progress=False, letters="A", noise=(0.002, 10.0))
    assert set(exact) == {(row, "A") for row in table2.ROWS}
    assert noisy[(table2.ROWS[2], "A")] == exact[(table2.ROWS[2], "A")]
    assert any(noisy[(row, "A")] != exact[(row, "A")] for row in table2.ROWS[:2])  # the tactile rows do
    assert "B 037_scissors" not in table2.format_table(exact)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--noise", "0.001"], "two or three numbers"),
        (["--noise", "0.001", "5", "0.1", "2"], "two or three numbers"),
        (["--noise", "gelsight"], "or a sensor model: insight"),
        (["--movable"], "--movable needs --table"),
        (["--policy", "nonsense"], "invalid choice"),
        (["--trial", "frictio=0.3"], 'unknown parameter "frictio"; valid:'),
        (["--trial", "friction"], "expected KEY=VALUE"),
    ],
)
def test_bad_options_are_refused(argv, message, capsys):
    with pytest.raises(SystemExit):
        table2.main(argv)
    assert message in capsys.readouterr().err


def test_trial_overrides_reach_column_three_and_are_checked_first():
    # a lower friction lets grasps slip; the same grasps are tried, so only ③ (and ④) change
    firm = table2.run(pokes=16, seed=0, max_trials=4, progress=False, letters="A")
    slippery = table2.run(
        pokes=16, seed=0, max_trials=4, progress=False, letters="A", trial_params={"friction": 0.05}
    )
    for row in table2.ROWS:
        a, b = firm[(row, "A")], slippery[(row, "A")]
        assert (a["total"], a["free"], a["tried"]) == (b["total"], b["free"], b["tried"])
    assert sum(slippery[(r, "A")]["wins"] for r in table2.ROWS) < sum(
        firm[(r, "A")]["wins"] for r in table2.ROWS
    )
    with pytest.raises(ValueError, match="valid: .*friction"):
        table2.run(pokes=4, progress=False, letters="A", trial_params={"frictio": 0.5})
    with pytest.raises(ValueError, match="fix_while_closing does not apply"):
        table2.run(pokes=4, progress=False, letters="A", table=True, trial_params={"fix_while_closing": True})


def _cells(**overall):
    """Synthetic results: ``A=(raw, uGPIS, full)`` ④ as fractions per object letter."""
    return {
        (row, letter): None if v is None else {"overall": v}
        for letter, values in overall.items()
        for row, v in zip(table2.ROWS, values, strict=True)
    }


def test_ordering_is_strict_per_object_and_on_the_means():
    # A is in the paper's order; B has uGPIS below raw; C has two empty rows (0 < 0 is not ordered)
    results = _cells(A=(0.1, 0.2, 0.9), B=(0.5, 0.4, 0.9), C=(0.0, 0.0, 0.8))
    o = table2.ordering(results)
    assert o["objects"] == ["A"]
    np.testing.assert_allclose(o["means"], [20.0, 20.0, 260.0 / 3])
    assert o["means_ordered"] is False  # 20 < 20 fails
    assert "objects A 025_mug; means 20.0 / 20.0 / 86.7 % not ordered" in table2.format_ordering(results)
    o = table2.ordering(_cells(A=(0.1, 0.2, 0.9), B=(0.2, 0.5, 0.9), C=(0.15, 0.25, 0.85)))
    assert o["objects"] == ["A", "B", "C"] and o["means_ordered"] is True
    assert table2.ordering(_cells(A=(0.1, 0.2, 0.9)))["objects"] == ["A"]  # one object run


def test_a_pending_ugpis_row_orders_nothing():
    o = table2.ordering(_cells(A=(0.1, None, 0.9), B=(0.1, None, 0.9)))
    assert o == {"objects": [], "means": [], "means_ordered": False}


def test_the_cli_ends_with_the_ordering_line(capsys):
    assert table2.main(["--pokes", "6", "--trials", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("paper's order of ④"))
    # six pokes leave fewer than Alg. 2's 10 points: the raw row is empty, 0 % on every object
    assert "; means 0.0 / " in line
