"""``fistd explore`` in a real headless browser (Chromium from Debian's packages, driven by
Playwright): the page loads, buttons touch the object, the page shows what changed, a grasp is
planned and tried, and the session is saved."""

import shutil
import socket
import time

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium on PATH (scripts/test.sh installs Debian's package)"
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(condition, timeout: float = 60.0) -> None:
    t = time.monotonic()
    while not condition():
        if time.monotonic() - t > timeout:
            raise TimeoutError("the condition did not hold in time")
        time.sleep(0.1)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from fistd.explore_ui import ExploreApp
    from fistd.sampling import SamplingSession

    out = tmp_path_factory.mktemp("sessions")
    a = ExploreApp(SamplingSession("025_mug", seed=0), port=free_port(), out_dir=out)
    yield a
    a.server.stop()


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module (Playwright's sync API runs one per thread)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
        )
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(app, browser):
    pg = browser.new_page(viewport={"width": 1280, "height": 800})
    pg.goto(app.url)
    pg.get_by_role("button", name="Random poke").wait_for(timeout=60_000)
    yield pg
    pg.close()


def test_the_page_shows_the_scene_and_pokes_touch(app, page, tmp_path):
    page.get_by_text("touches 0", exact=False).wait_for(timeout=30_000)
    time.sleep(1.0)  # let three.js draw the object
    before = page.screenshot()
    for _ in range(4):
        page.get_by_role("button", name="Random poke").click()
    wait_for(lambda: app.session.touches == 4)
    contacts = app.session.info["n_contacts"]
    page.get_by_text(f"contacts {contacts}", exact=False).wait_for(timeout=30_000)
    page.get_by_text("025_mug", exact=False).first.wait_for()
    time.sleep(1.0)
    after = page.screenshot()
    assert before != after  # the contacts, the probe and the top 5 were drawn
    # Hiding the object (the concealed setting) changes the picture too.
    page.get_by_text("Object", exact=True).click()
    wait_for(lambda: not app.object.visible)


def test_a_grasp_is_planned_and_tried_from_the_page(app, page):
    for _ in range(12):
        page.get_by_role("button", name="Random poke").click()
    wait_for(lambda: app.session.touches >= 16)
    page.get_by_role("button", name="Plan grasp and try it").click()
    page.get_by_text("Grasp", exact=False).first.wait_for(timeout=120_000)
    wait_for(lambda: app.md_result.content.startswith("**Grasp"), timeout=120)
    text = app.md_result.content
    assert "trial" in text or "none found" in text
    if "trial" in text and "collides" not in text:
        page.get_by_role("button", name="Replay the trial").click()
        page.get_by_text("replaying the trial", exact=False).wait_for(timeout=30_000)


def test_the_session_is_saved_from_the_page(app, page, tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    box = page.get_by_role("textbox").first
    box.fill("pytest-session")
    box.press("Enter")
    wait_for(lambda: app.t_name.value == "pytest-session")
    page.get_by_role("button", name="Save session").click()
    npz = app.out_dir / "pytest-session.npz"
    wait_for(lambda: npz.exists() and (app.out_dir / "pytest-session.glb").exists())
    from fistd.recognition import testset

    rows = testset.load(npz)
    assert rows[-1]["pattern"] == "human" and len(rows[-1]["points"]) == app.session.info["n_contacts"]
    wait_for(lambda: (tmp_path / "fistd" / "pytest-session-v0").exists())
    page.get_by_text("saved", exact=False).first.wait_for(timeout=30_000)
    assert np.isfinite(rows[-1]["pose"]).all()


def test_human_render_mode_shows_the_episode_in_the_browser(browser):
    """``render_mode="human"`` serves a viewer whose page follows the episode."""
    import fistd  # noqa: F401  (registers the env)
    import gymnasium as gym

    env = gym.make("fistd/TactileExplore-v0", render_mode="human", render_options={"port": free_port()})
    env.reset(seed=0)
    viewer = env.unwrapped._viewer
    assert viewer is not None and viewer.frames == 1
    page = browser.new_page()
    page.goto(viewer.url)
    page.get_by_text("touches 0", exact=False).wait_for(timeout=60_000)
    for _ in range(3):
        env.step(np.array([0.0, 1.0, 0.0, 0.0], np.float32))
    page.get_by_text("touches 3", exact=False).wait_for(timeout=30_000)
    page.close()
    assert viewer.frames == 4
    env.close()
    assert env.unwrapped._viewer is None
