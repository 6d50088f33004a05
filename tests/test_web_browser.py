"""The tablet page in a real browser (Debian's Chromium through Playwright).

A simulated robot session: the real RecoveryLoop over the bite-acquisition pipeline
(fake backends) with ``InterfaceHuman(WebInterface(...))`` as the human, so all four
questions are asked; the test taps the page like a person and checks that the loop
received exactly what was tapped. Screenshots of every screen go to
``test-output/screens/`` (git-ignored) for a person to look at.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from feeding_fakes import fake_backends, fake_confidences
from playwright.sync_api import Browser, Page, expect, sync_playwright

from modularhil.events import QueryEvent
from modularhil.feeding.pipeline import BiteAcquisition, crop_box
from modularhil.feeding.plate import generate_plate
from modularhil.feeding.questions import POINT_INSTRUCTIONS, PlateQuestions, make_question
from modularhil.interfaces import InterfaceHuman, TimeoutPolicy
from modularhil.interfaces.questionnaire import QUESTIONS
from modularhil.interfaces.web import WebInterface
from modularhil.querying import make_algorithm
from modularhil.recovery import Query, RecoveryLoop
from modularhil.selectors import make_selector

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SCREENS = Path(__file__).resolve().parents[1] / "test-output" / "screens"
TABLET = {"width": 1024, "height": 768}
PORTRAIT = {"width": 820, "height": 1180}
PHONE = {"width": 390, "height": 844}
TOKEN = "pairing-token-for-tests"
WAIT_MS = 10_000


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not CHROMIUM.exists():
        pytest.fail(f"Chromium not found at {CHROMIUM}: apt-get install chromium")
    SCREENS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def web() -> Iterator[WebInterface]:
    with WebInterface(token=TOKEN) as w:
        yield w


def new_page(browser: Browser, viewport: dict[str, int]) -> Page:
    page = browser.new_page(viewport=viewport, has_touch=False)  # type: ignore[arg-type]
    page.set_default_timeout(WAIT_MS)
    return page


def shot(page: Page, name: str) -> None:
    page.evaluate("window.scrollTo(0, 0)")  # a full-page shot draws the sticky banner there
    page.screenshot(path=str(SCREENS / f"{name}.png"), full_page=True)


class Robot(threading.Thread):
    """Runs ``work`` in the background; :meth:`result` re-raises its failure."""

    def __init__(self, work: Callable[[], Any]) -> None:
        super().__init__(daemon=True)
        self.work = work
        self.value: Any = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.value = self.work()
        except BaseException as e:
            self.error = e

    def result(self, timeout: float = 20.0) -> Any:
        self.join(timeout)
        assert not self.is_alive(), "the robot thread did not finish"
        if self.error is not None:
            raise self.error
        return self.value


def wait_image(page: Page) -> dict[str, float]:
    page.wait_for_function(
        "() => { const i = document.getElementById('qimage');"
        " return i && i.complete && i.naturalWidth > 0; }"
    )
    bb = page.locator("#qimage").bounding_box()
    assert bb is not None
    return bb


def tap_image(page: Page, bb: dict[str, float], size: tuple[int, int], px: float, py: float):
    """Tap the image where image pixel (px, py) is shown; the image pixel the page
    should send for that tap (from the displayed scale)."""
    w, h = size
    sx, sy = round(bb["x"] + px * bb["width"] / w), round(bb["y"] + py * bb["height"] / h)
    page.mouse.click(sx, sy)
    return (sx - bb["x"]) * w / bb["width"], (sy - bb["y"]) * h / bb["height"]


def no_horizontal_scroll(page: Page) -> None:
    widths = page.evaluate(
        "() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]"
    )
    assert widths[0] <= widths[1], f"horizontal scrolling: {widths}"


def small_targets(page: Page) -> list[str]:
    """Visible buttons/choices smaller than 64 x 64 CSS px."""
    small: list[str] = page.evaluate(
        """() => [...document.querySelectorAll('button, .opt, input[type=text]')]
             .filter(e => e.offsetParent !== null)
             .map(e => [e.textContent.trim() || e.id, e.getBoundingClientRect()])
             .filter(([_, r]) => r.height < 64 || r.width < 64)
             .map(([t, r]) => t + ' ' + Math.round(r.width) + 'x' + Math.round(r.height))"""
    )
    return small


def on_screen(page: Page, selector: str) -> None:
    """``selector`` is wholly inside the viewport, the page not scrolled: visible
    without scrolling."""
    assert page.evaluate("window.scrollY") == 0
    viewport = page.viewport_size
    bb = page.locator(selector).bounding_box()
    assert viewport is not None and bb is not None
    inside = (
        bb["x"] >= 0
        and bb["y"] >= 0
        and bb["x"] + bb["width"] <= viewport["width"]
        and bb["y"] + bb["height"] <= viewport["height"]
    )
    assert inside, f"{selector} at {bb} is not inside the {viewport} viewport"


def test_a_robot_session_answered_by_tapping_the_page(browser: Browser, web: WebInterface):
    plate = generate_plate("savory-salad", 1)
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    rng = np.random.default_rng(0)
    loop = RecoveryLoop(
        pipeline.graph(),
        pipeline.policies(plate.image, rng),
        make_selector("topo"),
        make_algorithm("query-for-all"),
    )
    human = InterfaceHuman(web, TimeoutPolicy(seconds=120))
    human.new_episode(1, PlateQuestions(plate.image, plate.foods))
    proceed = threading.Event()
    actions: list[Any] = []

    class Arm:
        def execute(self, action: Any) -> bool:
            actions.append(action)
            web.status("executing", "Picking up the lettuce.")
            assert proceed.wait(20)
            return True

    def session() -> tuple[Any, dict[str, int]]:
        record = loop.run(plate.image, human, Arm())
        web.status("succeeded", "I picked up the lettuce.")
        return record, web.questionnaire("Method A", 120)

    page = new_page(browser, TABLET)
    page.goto(web.url)
    expect(page.locator("[data-screen=idle]")).to_be_visible()
    expect(page.locator("#status-label")).to_have_text("Ready")
    shot(page, "00-idle")
    robot = Robot(session)
    robot.start()

    # (1) food: a wrong free-text answer is refused with the server's message
    expect(page.locator("[data-screen=food] #prompt")).to_have_text(
        "Could you tell me a food item that is on the plate?"
    )
    wait_image(page)
    expect(page.locator("#status-label")).to_have_text("Waiting for you")
    expect(page.locator("#countdown-value")).to_have_text(re.compile(r"^[12]:\d\d$"))
    shot(page, "01-food")
    for food in plate.foods:
        expect(page.locator(f"button[data-food='{food}']")).to_be_visible()
    page.fill("#food-text", "pizza")
    page.click("#food-send")
    error = page.locator("[data-screen=food] [data-role=error]")
    expect(error).to_be_visible()
    expect(error).to_contain_text("I don't know the food 'pizza'")
    assert web.broker.state()["question"]["kind"] == "food"  # still open
    shot(page, "02-food-refused")
    page.click("button[data-food='lettuce']")

    # (2) box: a too-small box is refused; Redo; two opposite corners around a lettuce
    expect(page.locator("[data-screen=box]")).to_be_visible()
    bb = wait_image(page)
    size = (plate.image.shape[1], plate.image.shape[0])
    expect(page.locator("#change-food")).to_have_text("Not the lettuce?")
    shot(page, "03-box")
    tap_image(page, bb, size, 300, 200)
    tap_image(page, bb, size, 301, 201)
    page.click("#confirm")
    error = page.locator("[data-screen=box] [data-role=error]")
    expect(error).to_contain_text("that box is too small")
    shot(page, "04-box-refused")
    page.click("#redo")
    expect(page.locator("#confirm")).to_be_disabled()
    item = plate.visible_items("lettuce")[0]
    x1, y1, x2, y2 = item.bbox
    a = tap_image(page, bb, size, x2, y2)  # bottom-right first: any order is fine
    b = tap_image(page, bb, size, x1, y1)
    expect(page.locator("svg.overlay rect")).to_have_count(3)
    shot(page, "05-box-drawn")
    page.click("#confirm")
    box = [min(a[0], b[0]), min(a[1], b[1]), max(a[0], b[0]), max(a[1], b[1])]

    # (3) skill
    expect(page.locator("[data-screen=skill] #prompt")).to_have_text(
        "For the food item on the plate, what skill should I use?"
    )
    wait_image(page)
    shot(page, "06-skill")
    page.click("button[data-skill='scoop']")

    # (4) points on the crop, scaled up, with the skill's instructions
    expect(page.locator("[data-screen=points]")).to_be_visible()
    expect(page.locator("#instructions")).to_have_text(POINT_INSTRUCTIONS["scoop"])
    bb = wait_image(page)
    state = web.broker.state()["question"]
    crop_size = tuple(state["image_size"])
    assert bb["width"] >= 3 * crop_size[0]  # a small crop is shown large
    cw, ch = crop_size
    p = tap_image(page, bb, crop_size, 0.2 * cw, 0.5 * ch)
    q = tap_image(page, bb, crop_size, 0.8 * cw, 0.4 * ch)
    expect(page.locator("svg.overlay line")).to_have_count(2)
    shot(page, "07-points-drawn")
    page.click("#confirm")

    # thank you while the robot executes
    expect(page.locator("[data-screen=idle]")).to_contain_text("Thank you!")
    expect(page.locator("#status-label")).to_have_text("Picking up food")
    shot(page, "08-thanks-executing")
    proceed.set()

    # the questionnaire: Submit only once all four are answered
    expect(page.locator("[data-screen=questionnaire]")).to_be_visible()
    for key, (title, text) in QUESTIONS.items():
        item_box = page.locator(f"fieldset[data-item={key}]")
        expect(item_box.locator("legend")).to_have_text(title)
        expect(item_box.locator(".likert-q")).to_have_text(text)
    submit = page.locator("#form-submit")
    expect(submit).to_be_disabled()
    shot(page, "09-questionnaire")
    chosen = {"mental_physical_demand": 2, "effort": 1, "subjective_success": 5, "satisfaction": 4}
    for n, (key, v) in enumerate(chosen.items()):
        if n == len(chosen) - 1:
            expect(submit).to_be_disabled()
        page.click(f"label[data-likert={key}-{v}]")
    expect(submit).to_be_enabled()
    shot(page, "10-questionnaire-filled")
    assert small_targets(page) == []
    submit.click()
    expect(page.locator("[data-screen=idle]")).to_contain_text("Your answers are saved.")
    shot(page, "11-thanks")

    record, scores = robot.result()
    assert scores == chosen
    answers = {e.module: e.answer for e in record.events if isinstance(e, QueryEvent)}
    assert list(answers) == ["food_type", "bounding_box", "skill", "skill_parameters"]
    assert answers["food_type"]["food"] == "lettuce"
    assert answers["bounding_box"]["food"] == "lettuce"
    assert answers["bounding_box"]["box"] == pytest.approx(box, abs=1.0)
    assert answers["skill"]["skill"] == "scoop"
    ox, oy, cx2, cy2 = crop_box(answers["bounding_box"]["box"], plate.image.shape)
    assert (cx2 - ox, cy2 - oy) == crop_size  # the crop shown is the box answered
    expected = [p[0] + ox, p[1] + oy, q[0] + ox, q[1] + oy]
    assert answers["skill_parameters"]["params"] == pytest.approx(expected, abs=1.0)
    assert answers["skill_parameters"]["skill"] == "scoop"
    assert actions[0]["params"] == answers["skill_parameters"]["params"]
    page.close()


def test_a_timeout_is_counted_down_and_then_shown(browser: Browser, web: WebInterface):
    plate = generate_plate("thanksgiving", 2)
    item = plate.visible_items("chicken")[0]
    parent = {"food": "chicken", "box": list(item.bbox)}
    query = Query("skill", 0, 0.26, {"bounding_box": parent}, {"skill": "skewer"}, 0.3)
    question = make_question(query, plate.image, plate.foods, "b1-q1")
    page = new_page(browser, TABLET)
    page.goto(web.url)
    robot = Robot(lambda: web.ask(question, 2.5))
    robot.start()
    countdown = page.locator("#countdown-value")
    expect(countdown).to_have_text(re.compile(r"^0:0[1-3]$"))
    expect(page.locator("#countdown")).to_have_class(re.compile("urgent"))
    shot(page, "12-countdown")
    with pytest.raises(TimeoutError):
        robot.result()
    web.status("thinking", "No answer in time: I will try on my own.")
    expect(page.locator("[data-screen=idle]")).to_contain_text("Time ran out")
    expect(page.locator("#countdown")).to_be_hidden()
    expect(page.locator("#status-detail")).to_have_text("No answer in time: I will try on my own.")
    shot(page, "13-timed-out")
    page.close()


def test_a_page_without_the_right_token_says_it_is_not_paired(browser: Browser, web: WebInterface):
    page = new_page(browser, TABLET)
    response = page.goto(web.url.replace(TOKEN, "wrong-token-123"))
    assert response is not None and response.status == 403
    expect(page.locator("h1")).to_have_text("Not paired")
    expect(page.locator("body")).to_contain_text("Wrong pairing token")
    shot(page, "14-not-paired-link")
    page.close()
    # a page already open when the robot was restarted with a new token
    page = new_page(browser, TABLET)
    message = "Wrong pairing token: scan the code on the robot again."
    page.route(
        re.compile(r".*/api/.*"), lambda route: route.fulfill(status=403, json={"error": message})
    )
    page.goto(web.url)
    expect(page.locator("[data-screen=panel]")).to_contain_text("Not paired")
    expect(page.locator("[data-screen=panel]")).to_contain_text(message)
    expect(page.locator("#status-label")).to_have_text("Not paired")
    shot(page, "15-not-paired-page")
    page.close()


@pytest.mark.parametrize(
    "name,viewport", [("phone", PHONE), ("portrait", PORTRAIT)], ids=["phone", "portrait"]
)
def test_small_and_portrait_screens_fit_and_work(
    browser: Browser, web: WebInterface, name: str, viewport: dict[str, int]
):
    plate = generate_plate("savory-salad", 1)
    food_q = make_question(
        Query("food_type", 0, 0.26, {}, {"food": "chicken", "ranked": [["chicken", 90.0]]}, 0.2),
        plate.image,
        plate.foods,
        "b1-q1",
    )
    chicken = plate.visible_items("chicken")[0]
    parent = {"food": "chicken", "box": list(chicken.bbox), "skill": "twirl"}
    ox, oy = crop_box(parent["box"], plate.image.shape)[:2]
    points_q = make_question(
        Query("skill_parameters", 1, 0.44, {"skill": parent}, None, 0.0),
        plate.image,
        plate.foods,
        "b1-q2",
    )
    page = new_page(browser, viewport)
    page.goto(web.url)

    robot = Robot(lambda: web.ask(food_q, 60))
    robot.start()
    expect(page.locator("[data-screen=food]")).to_be_visible()
    wait_image(page)
    no_horizontal_scroll(page)
    assert small_targets(page) == []
    # every food, the typed answer and its Send are on the screen, no scrolling needed
    for food in plate.foods:
        on_screen(page, f"button[data-food='{food}']")
    on_screen(page, "#food-text")
    on_screen(page, "#food-send")
    page.screenshot(path=str(SCREENS / f"{name}-food-viewport.png"))  # what is on the screen
    shot(page, f"{name}-food")
    page.fill("#food-text", "Bananas")  # a food, but not one on this plate
    page.click("#food-send")
    error = page.locator("[data-screen=food] [data-role=error]")
    expect(error).to_contain_text("'banana' is not on the plate")
    assert robot.is_alive()
    page.click("button[data-food='cherry tomato']")
    assert robot.result()["food"] == "cherry tomato"

    robot = Robot(lambda: web.ask(points_q, 60))
    robot.start()
    expect(page.locator("[data-screen=points]")).to_be_visible()
    bb = wait_image(page)
    no_horizontal_scroll(page)
    size = points_q.size
    assert size is not None
    a = tap_image(page, bb, size, 0.2 * size[0], 0.3 * size[1])
    b = tap_image(page, bb, size, 0.8 * size[0], 0.7 * size[1])
    page.locator("#confirm").scroll_into_view_if_needed()
    shot(page, f"{name}-points")
    assert small_targets(page) == []
    page.click("#confirm")
    got = robot.result()["params"]
    assert got == pytest.approx([a[0] + ox, a[1] + oy, b[0] + ox, b[1] + oy], abs=1.0)

    # a box for another food than the robot's (its label is not on the plate)
    box_q = make_question(
        Query("bounding_box", 2, 0.32, {"food_type": {"food": "banana"}}, None, 0.0),
        plate.image,
        plate.foods,
        "b1-q3",
    )
    robot = Robot(lambda: web.ask(box_q, 60))
    robot.start()
    expect(page.locator("[data-screen=box]")).to_be_visible()
    expect(page.locator("button[data-box-food='chicken']")).to_be_hidden()
    page.click("#change-food")  # "Not the banana?": the other foods
    bb = wait_image(page)
    no_horizontal_scroll(page)
    size = box_q.size
    assert size is not None
    item = plate.visible_items("chicken")[0]
    a = tap_image(page, bb, size, item.bbox[0], item.bbox[1])
    b = tap_image(page, bb, size, item.bbox[2], item.bbox[3])
    page.click("button[data-box-food='chicken']")
    expect(page.locator("button[data-box-food='chicken']")).to_have_attribute(
        "aria-pressed", "true"
    )
    expect(page.locator("#prompt")).to_contain_text("around the chicken?")
    shot(page, f"{name}-box-other-food")
    assert small_targets(page) == []
    page.click("#confirm")
    got = robot.result()
    assert got["food"] == "chicken"
    assert got["box"] == pytest.approx([a[0], a[1], b[0], b[1]], abs=1.0)

    robot = Robot(lambda: web.questionnaire("Method B", 60))
    robot.start()
    expect(page.locator("[data-screen=questionnaire]")).to_be_visible()
    no_horizontal_scroll(page)
    assert small_targets(page) == []
    shot(page, f"{name}-questionnaire")
    for key in QUESTIONS:
        page.click(f"label[data-likert={key}-3]")
    page.click("#form-submit")
    assert robot.result() == dict.fromkeys(QUESTIONS, 3)
    page.close()


def test_the_page_falls_back_to_polling_when_events_fail(browser: Browser, web: WebInterface):
    page = new_page(browser, TABLET)
    page.route(re.compile(r".*/api/events.*"), lambda route: route.abort())
    page.goto(web.url)
    expect(page.locator("[data-screen=idle]")).to_be_visible()
    web.status("executing", "Moving to the plate.")
    expect(page.locator("#status-detail")).to_have_text("Moving to the plate.")
    page.close()
