"""The live view in a real headless browser: Debian's chromium driven by selenium.

A keyboard teach runs in the simulator in a thread, as ``exanav teach --sim plaza
--view 0`` runs it (the chapter-5 :class:`~exanav.pipeline.landmarks.teach.Teacher`, the
:class:`~exanav.pipeline.cli.teach.KeyboardTeleop` with the view as its action source, paced
to real time); the browser opens the printed URL and the test checks that the page
loads, the image updates, the status shows, ArrowUp reaches the plant as a forward
command, releasing it stops, a page that goes away stops a held motion, and ``q``
ends the teach. Skipped, naming what is missing, without selenium, chromium or
chromedriver (``.ci/run`` installs both browsers' packages).
"""

from __future__ import annotations

import shutil
import threading
from typing import Any

import pytest

from exanav.pipeline.landmarks.teach import TeachConfig
from exanav.pipeline.runner import run
from exanav.robot.types import Command

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")

pytestmark = pytest.mark.slow

WAIT_S = 30.0  # generous: the machine is shared and the first frames compile kernels


class CommandLog:
    """A plant wrapper that keeps every command the loop sends (the robot's view)."""

    def __init__(self, plant: Any) -> None:
        self.plant = plant
        self.commands: list[Command] = []

    def camera(self) -> Any:
        return self.plant.camera()

    @property
    def odometry_pose(self) -> Any:
        return self.plant.odometry_pose

    @property
    def true_pose(self) -> Any:
        return self.plant.true_pose

    def step(self, command: Command, dt: float) -> None:
        self.commands.append(command)
        self.plant.step(command, dt)

    @property
    def last(self) -> Command | None:
        return self.commands[-1] if self.commands else None


@pytest.fixture
def browser():
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed (pip install selenium)")
    if CHROMIUM is None:
        pytest.skip("chromium is not installed (apt-get install chromium)")
    if CHROMEDRIVER is None:
        pytest.skip("chromedriver is not installed (apt-get install chromium-driver)")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=900,700"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    yield driver
    driver.quit()


@pytest.fixture
def teach_run():
    """A simulated keyboard teach with the live view, running in a thread."""
    from exanav.pipeline.cli.teach import TEACH_ACTIONS, KeyboardTeleop
    from exanav.pipeline.landmarks.features import create
    from exanav.pipeline.landmarks.teach import Teacher
    from exanav.pipeline.view import LiveView
    from exanav.robot.sim import Simulation

    plant = CommandLog(Simulation.at_offset("plaza", 0.0, seed=0, device="cpu"))
    teacher = Teacher(create("orb", 300), TeachConfig(), name="browser")
    view = LiveView(port=0, plant=plant, teleop=TEACH_ACTIONS)
    teleop = KeyboardTeleop(teacher, None, pace_s=0.1, extra=view.take_actions)
    result: dict[str, Any] = {}

    def drive() -> None:
        result["log"] = run(teacher, plant, rate_hz=10.0, max_time_s=300.0,
                            before_step=teleop, stop_when=teleop.stop_when, sinks=[view])

    thread = threading.Thread(target=drive, daemon=True)
    thread.start()
    yield view, plant, teacher, thread, result
    teleop.quit = True  # end the teach whatever failed

    thread.join(timeout=WAIT_S)


def _frame_pixels(driver: Any) -> tuple[int, str] | None:
    """The shown frame's number and pixels (a data URL), once it has loaded."""
    return driver.execute_script("""
        const img = document.getElementById("view");
        if (!img.complete || img.naturalWidth === 0 || !img.dataset.frame) { return null; }
        const c = document.createElement("canvas");
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        c.getContext("2d").drawImage(img, 0, 0);
        return [Number(img.dataset.frame), c.toDataURL("image/png")];
    """)


def _status(driver: Any, key: str) -> str:
    """The text the page shows in its status row ``key`` ("" before the first poll)."""
    return driver.execute_script(
        "const row = document.getElementById('row-' + arguments[0]);"
        "return row === null ? '' : row.cells[1].textContent;", key)


def test_page_shows_the_run_and_drives_the_robot(browser: Any, teach_run: Any) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    view, plant, teacher, thread, result = teach_run
    wait = WebDriverWait(browser, WAIT_S, poll_frequency=0.05)
    browser.get(view.url)
    assert browser.title == "exanav live view"

    wait.until(lambda d: _status(d, "status") == "teaching")
    assert _status(browser, "mode") == "stopped"
    assert _status(browser, "battery") == "n/a"  # the simulator has none
    first = wait.until(_frame_pixels)
    second = wait.until(lambda d: (p := _frame_pixels(d)) and p[0] > first[0] and p)
    assert second[1] != first[1], "the image did not change between frames"

    assert plant.last is not None and plant.last.v == 0.0
    keys = ActionChains(browser)
    keys.key_down(Keys.ARROW_UP).perform()
    wait.until(lambda d: plant.last.v > 0)
    assert plant.last == Command(TeachConfig().forward_speed_m_s, 0.0)
    wait.until(lambda d: _status(d, "mode") == "forward")
    keys.key_up(Keys.ARROW_UP).perform()
    wait.until(lambda d: plant.last.v == 0.0 and _status(d, "mode") == "stopped")
    assert view.teleop.lost == 0
    wait.until(lambda d: len(teacher.route.segments) == 1)  # releasing closed the segment

    ActionChains(browser).key_down(Keys.ARROW_UP).perform()
    wait.until(lambda d: plant.last.v > 0)
    browser.get("about:blank")  # the page goes away with the key held: no key-up, no beat
    wait.until(lambda d: plant.last.v == 0.0)
    assert view.teleop.lost == 1

    browser.get(view.url)
    wait.until(lambda d: _status(d, "status") == "teaching")
    ActionChains(browser).send_keys("q").perform()
    thread.join(timeout=WAIT_S)
    assert not thread.is_alive() and result["log"].stop_reason == "stop_when"
    assert len(teacher.finish().segments) == 2
