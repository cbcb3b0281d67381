"""Chitrakar Studio in a real browser (Debian's headless Chromium through Playwright): upload,
generate, gallery, choice, preview and a download, against the real server on a free port."""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from _harness import (
    booth_config,
    finished_job,
    http_call,
    robot_config,
    robot_toml,
    send_to_robot,
    spans,
    wait_until,
)
from fake_ur import FakeUR
from PIL import Image

from chitrakar.output import animate, score
from chitrakar.web import StudioOptions, open_server

CHROMIUM = Path("/usr/bin/chromium")
# the README's picture of the page; rewritten only when asked (CHITRAKAR_UPDATE_DOCS=1), so that
# a test run leaves the work tree as it was
DOCS_SCREENSHOT = Path(__file__).resolve().parent.parent / "docs" / "studio.png"
# quiet and offline: no first-run pages, no component or sync traffic, no QUIC probes
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason="needs Debian's Chromium at /usr/bin/chromium (apt-get install chromium)",
    ),
]
sync_api = pytest.importorskip(
    "playwright.sync_api", reason="needs the playwright Python package (pip install playwright)"
)
expect = sync_api.expect


def save_for_docs(shot: Path, target: Path) -> None:
    """The screenshot with a 256-colour palette: a third of the size, no visible loss."""
    with Image.open(shot) as image:
        palette = image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    palette.save(target, optimize=True)


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """Debian's headless Chromium, closed afterwards."""
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
        )
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def serving(data_dir: Path, **options: Any) -> Iterator[Any]:
    """The real server (uvicorn) on 127.0.0.1 and a free port, in a thread, until the block ends."""
    bound = open_server(StudioOptions("127.0.0.1", 0, data_dir, **options))
    thread = threading.Thread(target=bound.run, name="studio", daemon=True)
    thread.start()
    wait_until(
        lambda: bound.server.started or not thread.is_alive(), 10, "the Studio server to start"
    )
    assert bound.server.started, "the server did not start"
    try:
        yield bound
    finally:
        bound.server.should_exit = True
        thread.join(10)
    assert not thread.is_alive()


@pytest.fixture
def robot(make_fake_ur: Any) -> FakeUR:
    """A loopback stand-in for the UR controller whose first program runs until stopped."""
    return make_fake_ur(run_polls=2, program_polls={0: 10**9})  # type: ignore[no-any-return]


@pytest.fixture
def studio(tmp_path: Path, robot: FakeUR) -> Iterator[str]:
    """The real server (uvicorn) on 127.0.0.1 and a free port, in a thread, with the robot."""
    config = robot_config(tmp_path / "robot.toml", robot)
    with serving(tmp_path / "data", config_path=config) as bound:
        yield bound.url


def test_upload_generate_choose_preview_download_send_stop(
    studio: str, robot: FakeUR, astronaut_png: Path, tmp_path: Path
) -> None:
    problems: list[str] = []
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 960}, accept_downloads=True)
        # a script error or a refused resource (CSP) shows up here
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.on(
            "console",
            lambda msg: problems.append(f"console: {msg.text}") if msg.type == "error" else None,
        )
        page.goto(studio)
        assert page.title() == "Chitrakar Studio"
        assert page.locator("#take-photo").is_hidden()  # no camera configured
        expect(page.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: ready")

        page.set_input_files("#photo-input", str(astronaut_png))
        page.wait_for_selector("#photo-preview", state="visible")
        page.select_option("#points", "2000")
        page.select_option("#variants", "4")
        page.click("#more summary")
        page.fill("#max-size", "300")
        page.fill("#seed", "2026")  # the same curves every run
        page.click("#generate")

        # the page's CSP forbids eval, so no wait_for_function: Playwright's own assertions
        expect(page.locator(".variant")).to_have_count(4, timeout=60_000)
        for k in range(4):  # a thumbnail that failed to load is a console error
            expect(page.locator(".variant img").nth(k)).to_have_js_property("complete", True)
        assert "likeness 0." in page.inner_text(".variant[data-variant='1']")
        assert page.inner_text("#progress-text") == "4 variants ready"
        # the gallery says what its likeness numbers are (the server's words for them)
        info = page.inner_text("#gallery-info")
        assert any(f"Likeness: {m}." in info for _, m in score.RANKED_BY.values()), info
        page.click(".variant[data-variant='3']")
        page.wait_for_selector("#viewer", state="visible")
        expect(page.locator("#viewer-photo")).to_have_js_property("complete", True)
        expect(page.locator("#viewer-curve")).to_have_js_property("complete", True)
        shot = tmp_path / "studio.png"
        page.screenshot(path=str(shot))
        if os.environ.get("CHITRAKAR_UPDATE_DOCS"):
            save_for_docs(shot, DOCS_SCREENSHOT)

        page.click("#choose")
        page.wait_for_selector("#chosen-mark", state="visible")
        assert "✓ chosen" in page.inner_text(".variant[data-variant='3']")
        expect(page.locator("#preview-play")).to_be_enabled()
        assert "planned" in page.inner_text("#plan-text")
        total = page.inner_text("#clock-total")
        assert total != "0:00"
        page.click("#preview-play")
        expect(page.locator("#clock")).not_to_have_text("0:00")  # the clock runs
        expect(page.locator("#preview-play")).to_have_text("❚❚ Pause")

        with page.expect_download() as download_info:
            page.click("#dl-urscript")
        download = download_info.value
        assert download.suggested_filename.endswith("-03-ur5.script")  # the device in the name
        saved = tmp_path / download.suggested_filename
        download.save_as(saved)
        assert saved.read_text().splitlines()[0] == "def chitrakar_001():"
        # the time-lapse of the drawing on this device (timelapse.js), made when asked for
        with page.expect_download(timeout=120_000) as lapse_info:
            page.click("#dl-timelapse-gif")
        lapse = tmp_path / lapse_info.value.suggested_filename
        lapse_info.value.save_as(lapse)
        assert lapse.name.endswith("-03-timelapse-ur5.gif")
        with Image.open(lapse) as gif:
            assert gif.n_frames == 600  # 20 s at 30 fps
        mp4 = page.locator("#dl-timelapse-mp4")
        if animate.encoder_available("mp4"):  # the video extra
            expect(mp4).to_be_visible()
        else:
            expect(mp4).to_be_hidden()

        # send to the robot: a confirmation first, then progress, then Stop
        page.click("#send")
        expect(page.locator("#confirm-send")).to_be_visible()
        confirm = page.inner_text("#confirm-text")
        assert "Variant 3" in confirm and " mm" in confirm and "127.0.0.1" in confirm
        assert "planned" in confirm
        page.click("#confirm-draw")
        # "program 1 of" once the controller runs it (before: "Sending ...")
        expect(page.locator("#send-text")).to_contain_text("Drawing variant 3")
        expect(page.locator("#send-text")).to_contain_text(re.compile(r"program 1 of \d+"))
        expect(page.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: drawing")
        assert len(robot.programs) == 1
        page.click("#pause")  # the dashboard's pause, then play
        expect(page.locator("#send-text")).to_contain_text("Paused variant 3")
        expect(page.locator("#pause")).to_have_text("▶ Play")
        assert robot.state == "PAUSED"
        page.click("#pause")
        expect(page.locator("#send-text")).to_contain_text("Drawing variant 3")
        assert "play" in robot.commands
        page.click("#stop")
        expect(page.locator("#send-text")).to_contain_text("Stopped after")
        expect(page.locator("#send-text")).to_contain_text("pen lifted")
        # stopped, then the pen lifted where it stood
        assert "stop" in robot.commands and len(robot.programs) == 2
        assert robot.programs[1].startswith(b"def chitrakar_lift():")
        # nothing acknowledged (no program finished, no position streamed), but the pen may
        # have touched the sheet: Resume (from where the arm stands) or a new sheet, confirmed,
        # and from the start; never a plain Send over it
        expect(page.locator("#send-text")).to_contain_text("at vertex 0 of")
        # the words offer what the buttons do (they said to start again, beside Resume)
        expect(page.locator("#send-text")).to_contain_text(
            "resume it from where the arm stands, or start again on a new sheet"
        )
        expect(page.locator("#resume")).to_be_visible()
        expect(page.locator("#send")).to_be_hidden()
        page.click("#new-sheet")
        expect(page.locator("#confirm-warning")).to_contain_text("put in a new one")
        page.click("#confirm-draw")
        expect(page.locator("#send-text")).to_contain_text("Finished variant 3")
        assert robot.programs[2].startswith(b"def chitrakar_001():")
        expect(page.locator("#send")).to_have_text("Draw again on a new sheet…")

        # a reload finds the job again (its id is in the address), choice included
        page.reload()
        expect(page.locator("#chosen-mark")).to_be_visible()
        expect(page.locator(".job")).to_have_count(1)
        # ... with what it was made from: its settings in the form and its photo, so it can
        # be generated again without uploading
        expect(page.locator("#points")).to_have_value("2000")
        expect(page.locator("#variants")).to_have_value("4")
        expect(page.locator("#seed")).to_have_value("2026")
        expect(page.locator("#photo-preview")).to_be_visible()
        expect(page.locator("#photo-name")).to_have_text("astronaut.png")
        expect(page.locator("#generate")).to_be_enabled()

        # the person deletes the job (after a confirmation): photo and curves gone
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-job")
        expect(page.locator(".job")).to_have_count(0)
        expect(page.locator("#gallery-card")).to_be_hidden()
        assert "job=" not in page.url
    assert problems == []


def test_the_token_page_takes_the_printed_address_and_says_a_wrong_token(tmp_path: Path) -> None:
    problems: list[str] = []
    with serving(tmp_path / "data", token="right-token") as bound, chromium() as browser:
        base = f"http://127.0.0.1:{bound.port}/"
        page = browser.new_page()
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.goto(base)
        expect(page.locator("#token-needed")).to_be_visible()
        expect(page.locator("#token-wrong")).to_be_hidden()  # none given yet
        page.fill("#token-input", "wrong-token")
        page.click("#token-form button")
        expect(page.locator("#token-wrong")).to_be_visible()
        # the printed address pasted into the same tab: only the fragment changes
        page.goto(f"{base}#token=right-token")
        # the page reloads and takes the token: wait for what only an accepted token gives
        # (#main is visible by default, before the module has run)
        expect(page.locator("#points option").first).to_be_attached()
        expect(page.locator("#main")).to_be_visible()
        expect(page.locator("#token-needed")).to_be_hidden()
        expect(page).not_to_have_url(re.compile("token"))  # kept out of the address bar
    assert problems == []


def test_a_failed_job_opened_again_still_says_why(
    studio: str, rocket_png: Path, tmp_path: Path
) -> None:
    problems: list[str] = []
    with chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 960})
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.goto(studio)
        page.set_input_files("#photo-input", str(rocket_png))
        page.select_option("#points", "2000")
        page.click("#generate")
        expect(page.locator("#error-text")).to_contain_text("No person found", timeout=60_000)
        hint = page.inner_text("#error-hint")
        assert "another photo" in hint
        # reopened (its photo fetched back into the form): the error and hint stay
        page.reload()
        # the photo fetched back into the form (a blob), which must not clear the error
        expect(page.locator("#photo-preview")).to_have_attribute("src", re.compile("^blob:"))
        expect(page.locator("#photo-preview")).to_be_visible()
        expect(page.locator("#error-text")).to_contain_text("No person found")
        expect(page.locator("#error")).to_be_visible()
        assert page.inner_text("#error-hint") == hint
        expect(page.locator("#delete-job")).to_be_visible()
    assert problems == []


def test_a_tab_shown_again_takes_the_choice_made_in_another(
    studio: str, astronaut_png: Path
) -> None:
    with chromium() as browser:
        # bypass_csp: this test dispatches the page's visibilitychange itself (headless
        # tabs never become hidden); the CSP is checked by the other tests
        context = browser.new_context(bypass_csp=True)
        first = context.new_page()
        first.goto(studio)
        first.set_input_files("#photo-input", str(astronaut_png))
        first.select_option("#points", "2000")
        first.select_option("#variants", "2")
        first.click("#more summary")
        first.fill("#max-size", "300")
        first.fill("#seed", "7")
        first.click("#generate")
        expect(first.locator(".variant")).to_have_count(2, timeout=60_000)
        second = context.new_page()
        second.goto(first.url)  # the same job, in another tab
        second.click(".variant[data-variant='2']")
        second.click("#choose")
        expect(second.locator("#chosen-mark")).to_be_visible()
        assert "✓ chosen" not in first.inner_text(".variant[data-variant='2']")
        first.evaluate("document.dispatchEvent(new Event('visibilitychange'))")
        expect(first.locator(".variant[data-variant='2']")).to_contain_text("✓ chosen")


def test_the_display_follows_whatever_the_robot_draws(
    data_dir: Path, chosen_job: str, tmp_path: Path, make_fake_ur: Any
) -> None:
    from _harness import copy_of

    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})  # runs until stopped
    config = robot_config(tmp_path / "robot.toml", fake)
    problems: list[str] = []
    with serving(copy_of(data_dir, tmp_path), config_path=config) as bound, chromium() as browser:
        screens = [
            browser.new_page(viewport={"width": 1280, "height": 900}),  # the audience's
            browser.new_page(viewport={"width": 820, "height": 1180}),  # a tablet's
        ]
        for screen in screens:
            screen.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
            screen.on(
                "console",
                lambda msg: (
                    problems.append(f"console: {msg.text}") if msg.type == "error" else None
                ),
            )
            screen.goto(bound.url + "display")
            expect(screen.locator("#caption")).to_have_text("Waiting for the next portrait")
        # the drawing is started elsewhere (the operator's page): the display follows it
        assert send_to_robot(bound.port, chosen_job, 2) == 200
        wait_until(fake.program_arrived.is_set, 10, "the first program at the robot")
        for screen in screens:
            expect(screen.locator("#caption")).to_contain_text("Drawing:")
            expect(screen.locator("#sheet")).to_have_attribute("data-vertex", re.compile(r"^\d+$"))
            box = screen.locator("#sheet").bounding_box()
            assert box is not None and box["width"] > 300  # the sheet fills the screen
        assert http_call(bound.port, "POST", "/api/robot/pause", {})[0] == 200
        for screen in screens:
            expect(screen.locator("#caption")).to_contain_text("Paused at")
        assert http_call(bound.port, "POST", "/api/robot/stop", {})[0] == 200
        for screen in screens:
            expect(screen.locator("#caption")).to_contain_text("Stopped at")
            expect(screen.locator("#caption")).to_contain_text("the pen is lifted")
    fake.close()
    assert problems == []


@contextlib.contextmanager
def chromium_with_camera(frames: Path) -> Iterator[Any]:
    """Chromium whose camera shows ``frames`` (an MJPEG file), allowed without asking."""
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM),
            headless=True,
            args=[
                *CHROMIUM_ARGS,
                "--use-fake-ui-for-media-stream",
                "--use-fake-device-for-media-stream",
                f"--use-file-for-fake-video-capture={frames}",
            ],
        )
        try:
            yield browser
        finally:
            browser.close()


def test_the_browsers_camera_takes_the_sitter(tmp_path: Path, astronaut: Any, studio: str) -> None:
    import io

    # the sitter in front of the tablet: the astronaut, as the camera's frames
    frame = io.BytesIO()
    Image.fromarray(astronaut).save(frame, format="JPEG", quality=90)
    frames = tmp_path / "sitter.mjpeg"
    frames.write_bytes(frame.getvalue() * 30)
    problems: list[str] = []
    with chromium_with_camera(frames) as browser:
        page = browser.new_page(viewport={"width": 820, "height": 1180})  # a tablet
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.goto(studio)
        page.click("#webcam-start")
        expect(page.locator("#viewfinder")).to_be_visible()
        expect(page.locator("#webcam")).to_have_js_property("videoWidth", 512)
        page.click("#webcam-shoot")
        expect(page.locator("#countdown")).to_have_text("3")  # time to sit still
        expect(page.locator("#photo-preview")).to_be_visible(timeout=10_000)
        expect(page.locator("#viewfinder")).to_be_hidden()
        # each visitor's photo is named by when it was taken, not "camera.jpg"
        expect(page.locator("#photo-name")).to_have_text(
            re.compile(r"^camera-\d{4}-\d\d-\d\d-\d{6}\.jpg$")
        )
        expect(page.locator("#photo-preview")).to_have_js_property("naturalWidth", 512)
        page.select_option("#points", "2000")
        page.click("#generate")
        expect(page.locator(".variant").first).to_be_visible(timeout=90_000)


def test_a_confirmation_sends_what_it_named_not_another_tabs_choice(
    tmp_path: Path, robot: FakeUR
) -> None:
    import json
    import urllib.request

    config = robot_config(tmp_path / "robot.toml", robot)
    job = finished_job(tmp_path / "data", 1, chosen=1)  # no pipeline: two small rings
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        base = f"http://127.0.0.1:{bound.port}"
        page = browser.new_page(viewport={"width": 1280, "height": 960})
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.goto(f"{base}/?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        expect(page.locator("#plan-text")).to_contain_text("planned")
        expect(page.locator("#send")).to_be_enabled()
        page.click("#send")
        expect(page.locator("#confirm-text")).to_contain_text("Variant 1")
        # meanwhile another tab chooses variant 2
        request = urllib.request.Request(
            f"{base}/api/jobs/{job}/choose",
            json.dumps({"variant": 2}).encode(),
            {"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=10) as answer:
            assert json.loads(answer.read())["chosen"] == 2
        page.click("#confirm-draw")
        # refused, and the page shows the job as it is now; the robot drew nothing
        expect(page.locator("#error-text")).to_contain_text("variant 1 is no longer the chosen")
        expect(page.locator(".variant[data-variant='2']")).to_contain_text("✓ chosen")
        expect(page.locator("#choose")).to_be_visible()  # variant 1, shown, is not chosen now
        assert robot.programs == []
    assert problems == []


def test_next_sitter_clears_the_page_and_the_list_names_each_sitter(
    tmp_path: Path, astronaut_png: Path
) -> None:
    from _harness import ago, made

    data = tmp_path / "data"
    first = made(data, 1, ago(0.001), "Asha")  # the last visitor's portrait, finished
    problems: list[str] = []
    with serving(data) as bound, chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 960})
        page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.on(
            "console",
            lambda msg: problems.append(f"console: {msg.text}") if msg.type == "error" else None,
        )
        page.goto(f"{bound.url}?job={first}")
        expect(page.locator(".variant")).to_have_count(2)
        expect(page.locator("#sitter-name")).to_have_value("Asha")
        expect(page.locator("#photo-preview")).to_be_visible()
        page.click(".variant[data-variant='1']")
        expect(page.locator("#viewer")).to_be_visible()
        # the next visitor: nothing of the last one's on the screen or in the address
        page.click("#next-sitter")
        for gone in ("#gallery-card", "#viewer", "#photo-preview", "#error", "#progress"):
            expect(page.locator(gone)).to_be_hidden()
        expect(page.locator(".variant")).to_have_count(0)  # not kept, hidden, in the page
        expect(page.locator("#drop-text")).to_be_visible()
        expect(page.locator("#sitter-name")).to_have_value("")
        expect(page.locator("#generate")).to_be_disabled()
        assert "job=" not in page.url
        expect(page.locator(".job")).to_have_count(1)  # nothing was deleted
        # the second sitter, named, generated
        page.set_input_files("#photo-input", str(astronaut_png))
        page.fill("#sitter-name", "Ticket 42")
        page.select_option("#points", "2000")
        page.select_option("#variants", "2")
        page.click("#more summary")
        page.fill("#max-size", "300")
        page.fill("#seed", "2026")
        page.click("#generate")
        expect(page.locator(".variant")).to_have_count(2, timeout=60_000)
        expect(page).to_have_url(re.compile(r"\?job=[0-9a-f]{32}$"))
        expect(page.locator(".job-name")).to_have_text(["Ticket 42", "Asha"])  # newest first
        # named again afterwards
        page.fill("#sitter-name", "Ticket 43")
        page.click("#save-name")
        expect(page.locator(".job-name").first).to_have_text("Ticket 43")
        expect(page.locator("#save-name")).to_be_hidden()
        # sitter view: the screen shows this job only, and stays so after a reload
        page.check("#sitter-view")
        expect(page.locator("#history")).to_be_hidden()
        page.reload()
        expect(page.locator(".variant")).to_have_count(2)
        expect(page.locator("#sitter-view")).to_be_checked()
        expect(page.locator("#history")).to_be_hidden()
        page.uncheck("#sitter-view")
        expect(page.locator(".job")).to_have_count(2)
        # the end of the day: both portraits deleted, after a confirmation, and said so
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-day")
        expect(page.locator("#day-report")).to_contain_text("Deleted 2 portraits")
        expect(page.locator("#day-report")).to_contain_text("Ticket 43")
        expect(page.locator("#gallery-card")).to_be_hidden()
        expect(page.locator("#history")).to_be_hidden()
        assert "job=" not in page.url
    assert problems == []
    assert list((data / "jobs").iterdir()) == []


# issue 28: the plotter chosen is the device that draws; the artist's options


def test_the_plotter_chosen_on_the_page_draws_holds_and_stops_with_the_pen_lifted(
    tmp_path: Path, make_fake_grbl: Any
) -> None:
    from fake_grbl import FakeGrbl

    fake: FakeGrbl = make_fake_grbl(line_time=0.05)  # about 12 s a drawing: time to stop it
    config = tmp_path / "plotter.toml"
    config.write_text(f'[plotter]\nport = "{fake.port}"\ntimeout = 2.0\n')
    job = finished_job(tmp_path / "data", 1, chosen=1)  # no pipeline: two small rings
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 960})
        display = browser.new_page(viewport={"width": 1280, "height": 900})
        for screen in (page, display):
            screen.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        expect(page.locator("#robot-badge")).to_have_text(f"Plotter {fake.port}: ready")
        # no robot here: the plotter is the device shown first; the robot's plan is not sent
        # (the page says which device it draws on)
        expect(page.locator("#device")).to_have_value("grbl-servo")
        expect(page.locator("#send")).to_be_enabled()
        # the Drawing panel describes the plotter's plan, as the downloads do (not the robot's
        # sheet and time), and its preview's clock ends at that planned time
        plotted = plan_shown(page, bound.port, job, PLOTTER_SETUP, "on the GRBL pen plotter")
        assert "a4 portrait" in page.inner_text("#plan-text")
        assert "500 × 1000 mm sheet" not in page.inner_text("#plan-text")
        expect(page.locator("#device-text")).to_contain_text(f"planned {minutes_text(plotted)}")
        page.select_option("#preview-speed", "100")
        page.click("#preview-play")
        expect(page.locator("#preview-play")).to_have_text("▶ Preview drawing")  # played out
        expect(page.locator("#clock")).to_have_text(clock_text(plotted))
        # one rounding for both: the finished clock says the planned words' seconds (13.99 s:
        # it said 0:13 beside "planned 14 s")
        assert (minutes_text(plotted), clock_text(plotted)) == ("14 s", "0:14")
        page.select_option("#device", "ur5")
        expect(page.locator("#send")).to_be_disabled()
        expect(page.locator("#send")).to_have_text("Send to robot")
        expect(page.locator("#send-note")).to_contain_text("draws on the GRBL pen plotter")
        # the robot chosen (its files to download): the plotter still draws, and is described
        expect(page.locator("#plan-text")).to_contain_text("on the GRBL pen plotter")
        page.select_option("#device", "grbl-servo")
        expect(page.locator("#send")).to_have_text("Send to plotter")
        expect(page.locator("#send")).to_be_enabled()
        expect(page.locator("#send-note")).to_have_text("")
        page.click("#send")
        expect(page.locator("#confirm-title")).to_have_text("Draw it on the plotter?")
        confirm = page.inner_text("#confirm-text")
        assert (
            "Variant 1" in confirm and f"GRBL pen plotter, servo pen lift at {fake.port}" in confirm
        )
        display.goto(bound.url + "display")
        page.click("#confirm-draw")
        # progress: lines acknowledged of the total, and the time left
        expect(page.locator("#send-text")).to_contain_text("Drawing variant 1")
        expect(page.locator("#send-text")).to_contain_text(re.compile(r"line \d+ of \d+"))
        expect(page.locator("#send-text")).to_contain_text("left")
        expect(page.locator("#robot-badge")).to_have_text(f"Plotter {fake.port}: drawing")
        expect(display.locator("#caption")).to_contain_text("Drawing:")  # the audience's too
        page.click("#pause")  # a feed hold, then a cycle start
        expect(page.locator("#send-text")).to_contain_text("Paused (feed hold) variant 1")
        expect(page.locator("#pause")).to_have_text("▶ Play")
        assert fake.holds == 1
        page.click("#pause")
        expect(page.locator("#send-text")).to_contain_text("Drawing variant 1")
        wait_until(lambda: fake.resumes == 1, 10, "the cycle start at the plotter")
        page.click("#stop")
        expect(page.locator("#send-text")).to_contain_text("Stopped after")
        expect(page.locator("#send-text")).to_contain_text("pen lifted")
        # stopped at rest, then the profile's pen-up command: the pen is off the paper
        assert "M3 S0" in fake.received[-2:] and not fake.pen_down and not fake.alarm
        drawn = len(fake.received)
        assert drawn < 200  # stopped, not drawn to the end
        # where it stopped, resumable: Resume and New sheet, not Send
        expect(page.locator("#send-text")).to_contain_text("resume it from there")
        expect(page.locator("#resume")).to_be_visible()
        expect(page.locator("#new-sheet")).to_be_visible()
        expect(page.locator("#send")).to_be_hidden()
        page.click("#resume")
        expect(page.locator("#confirm-title")).to_have_text("Resume the drawing on the plotter?")
        expect(page.locator("#confirm-text")).to_contain_text(re.compile(r"From line \d+ of"))
        page.click("#confirm-draw")
        expect(page.locator("#send-text")).to_contain_text("Finished variant 1", timeout=30_000)
        expect(page.locator("#resume")).to_be_hidden()
        assert len(fake.received) > drawn and not fake.pen_down
    assert problems == []


#: The set-up the page asks the Studio's plotter's plan for, by default (A4 portrait).
PLOTTER_SETUP = "device=grbl-servo&paper=a4&orientation=portrait"


def minutes_text(seconds: float) -> str:
    """A planned time as the page's ``minutes`` (words.js) says it: to the nearest second, as
    its clock."""
    whole = animate.whole_seconds(seconds)
    return f"{seconds / 60:.1f} min" if whole >= 60 else f"{whole} s"


def plan_shown(page: Any, port: int, job: str, query: str, where: str) -> float:
    """The planned seconds of the variant's plan for ``query`` (the server's), once the Drawing
    panel describes it: on ``where``, its planned time, the preview's clock ending there."""
    status, plan = http_call(port, "GET", f"/api/jobs/{job}/variants/1/plan?{query}")
    assert status == 200, plan
    planned = float(plan["planned_s"])
    expect(page.locator("#plan-text")).to_contain_text(where)
    expect(page.locator("#plan-text")).to_contain_text(f"planned {minutes_text(planned)}")
    expect(page.locator("#clock-total")).to_have_text(clock_text(planned))
    return planned


def test_the_drawing_panel_describes_the_device_send_draws_on(
    tmp_path: Path, make_fake_grbl: Any, make_fake_ur: Any
) -> None:
    # a robot and a plotter: the Drawing panel shows the plan Send draws, the robot's on its
    # sheet or, the plotter chosen, the plotter's on the paper chosen
    grbl = make_fake_grbl()
    config = tmp_path / "both.toml"
    config.write_text(f'[plotter]\nport = "{grbl.port}"\n' + robot_toml(make_fake_ur()))
    job = finished_job(tmp_path / "data", 1, chosen=1)
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        page = watched(browser, problems)
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        expect(page.locator("#device")).to_have_value("ur5")
        robot = plan_shown(page, bound.port, job, "", "on the 500 × 1000 mm sheet")
        # the clock's total and the words round alike (4.55 s: it said 0:04 beside "5 s")
        assert (minutes_text(robot), clock_text(robot)) == ("5 s", "0:05")
        expect(page.locator("#send")).to_have_text("Send to robot")
        page.select_option("#device", "grbl-servo")
        plotted = plan_shown(page, bound.port, job, PLOTTER_SETUP, "on the GRBL pen plotter")
        assert plotted != robot
        expect(page.locator("#send")).to_have_text("Send to plotter")
        expect(page.locator("#send")).to_be_enabled()
        page.select_option("#paper", "a3")  # the plotter's plan on A3: Send's and the panel's
        a3 = "device=grbl-servo&paper=a3&orientation=portrait"
        on_a3 = plan_shown(page, bound.port, job, a3, "a3 portrait")
        page.click("#send")  # the confirmation names the plan the panel describes
        expect(page.locator("#confirm-text")).to_contain_text(f"planned {minutes_text(on_a3)}")
        at = f"GRBL pen plotter, servo pen lift at {grbl.port}"
        expect(page.locator("#confirm-text")).to_contain_text(at)
        page.click("#confirm-send button[value=cancel]")
        # a device the Studio does not draw on: its files; the panel shows the robot's again
        page.select_option("#paper", "a4")  # (the AxiDraw takes no A3: its files are refused)
        page.select_option("#device", "axidraw-v3")
        plan_shown(page, bound.port, job, "", "on the 500 × 1000 mm sheet")
        expect(page.locator("#send")).to_be_disabled()
    assert problems == []


def test_the_display_shows_the_plan_the_plotter_draws(tmp_path: Path, make_fake_grbl: Any) -> None:
    # the audience's display drew the robot's plan whatever drew, and placed the plotter's pen
    # by its vertex in it: now the plan the plotter draws, as the Studio's page shows it (here
    # 40 mm on A4: 103 vertices, the robot's plan at the job's 150 mm has 224)
    fake = make_fake_grbl(line_time=0.05)  # about 6 s a drawing: time to stop it midway
    config = tmp_path / "plotter.toml"
    config.write_text(f'[plotter]\nport = "{fake.port}"\ntimeout = 2.0\n')
    job = finished_job(tmp_path / "data", 1, chosen=1)
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        page, display = watched(browser, problems), watched(browser, problems)
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        page.fill("#draw-size", "40")
        page.press("#draw-size", "Tab")  # changed as the field is left
        query = f"{PLOTTER_SETUP}&size=40mm"
        planned = plan_shown(page, bound.port, job, query, "on the GRBL pen plotter")
        plan = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/plan?{query}")[1]
        robot = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/plan")[1]
        vertices = len(plan["preview"]["path_mm"])
        assert vertices < len(robot["preview"]["path_mm"])
        expect(page.locator("#device-text")).to_contain_text("40 × 40 mm")
        expect(page.locator("#send")).to_have_text("Send to plotter")
        expect(page.locator("#send")).to_be_enabled()
        display.goto(bound.url + "display")
        page.click("#send")
        expect(page.locator("#confirm-text")).to_contain_text("40 × 40 mm")
        page.click("#confirm-draw")
        expect(display.locator("#caption")).to_contain_text("Drawing:")
        # the display's words: the plan's size, where and planned time, as the page says them
        words = (
            f"40 × 40 mm on the {plan['device_label']}, {plan['paper']} · "
            f"planned {minutes_text(planned)}"
        )
        expect(display.locator("#plan-words")).to_have_text(words)
        expect(page.locator("#plan-text")).to_contain_text(words.split(" on ")[1].split(" · ")[0])
        sheet = display.locator("#sheet")
        expect(sheet).to_have_attribute("data-plan", plan["digest"])
        expect(sheet).to_have_attribute("data-vertices", str(vertices))
        wait_until(
            lambda: http_call(bound.port, "GET", "/api/robot")[1].get("line", 0) >= 20,
            10,
            "20 lines plotted",
        )
        assert http_call(bound.port, "POST", "/api/robot/stop", {})[0] == 200
        expect(display.locator("#caption")).to_contain_text("Stopped at")
        stopped = http_call(bound.port, "GET", "/api/robot")[1]
        assert stopped["state"] == "stopped" and 0 < stopped["move"] < vertices - 1, stopped
        # the pen where the plotter stopped: its vertex in the plotter's plan
        expect(sheet).to_have_attribute("data-vertex", str(stopped["move"]))
        at = [float(v) for v in display.get_attribute("#pen", "data-at").split(",")]
        assert at == plan["preview"]["path_mm"][stopped["move"]]
    assert problems == []


def test_a_size_typed_then_send_clicked_at_once_draws_that_size(
    tmp_path: Path, make_fake_grbl: Any
) -> None:
    # the operator types a size and clicks Send straight away: leaving the field (its change)
    # remade the plan and disabled Send under the very click that left it, so nothing
    # happened; now the click waits for the plan of the size shown and names it
    from chitrakar.devices.grbl import gcode_lines

    fake = make_fake_grbl()
    config = tmp_path / "plotter.toml"
    config.write_text(f'[plotter]\nport = "{fake.port}"\ntimeout = 2.0\n')
    job = finished_job(tmp_path / "data", 1, chosen=1)
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        page = watched(browser, problems)
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        plan_shown(page, bound.port, job, PLOTTER_SETUP, "on the GRBL pen plotter")
        expect(page.locator("#device-text")).to_contain_text("150 × 150 mm")  # the job's size
        expect(page.locator("#send")).to_be_enabled()
        page.fill("#draw-size", "40")
        page.click("#send")  # no Tab first: this click is what leaves the field
        expect(page.locator("#confirm-title")).to_have_text("Draw it on the plotter?")
        expect(page.locator("#confirm-text")).to_contain_text("40 × 40 mm")
        page.click("#confirm-draw")
        wait_until(
            lambda: http_call(bound.port, "GET", "/api/robot")[1]["state"] in ("done", "error"),
            30,
            "the plotter to finish",
        )
        done = http_call(bound.port, "GET", "/api/robot")[1]
        setup = {"device": "grbl-servo", "paper": "a4", "orientation": "portrait", "size": "40mm"}
        assert done["state"] == "done" and done["setup"] == setup, done
        assert done["size_mm"] == [40, 40]
        query = f"{PLOTTER_SETUP}&size=40mm"
        gcode = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/download/gcode?{query}")
        assert gcode[0] == 200 and fake.received == gcode_lines(gcode[1])
        expect(page.locator("#send-text")).to_contain_text("Finished variant 1")
    assert problems == []


def test_a_plotter_drawing_restored_after_a_restart_is_shown_and_resumed_on_its_own_paper(
    tmp_path: Path, make_fake_grbl: Any
) -> None:
    # after a restart the display drew the plotter's default paper with the pen at 0, and the
    # page's Resume named the set-up chosen on the page: now both are the drawing's own (here
    # A3 at 40 mm, the page showing A4 at the job's 150 mm)
    from _harness import assert_drawn_once, pen_down_segments

    from chitrakar.devices.grbl import gcode_lines

    fake = make_fake_grbl(line_time=0.05)
    config = tmp_path / "plotter.toml"
    config.write_text(f'[plotter]\nport = "{fake.port}"\ntimeout = 2.0\n')
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    setup = {"device": "grbl-servo", "paper": "a3", "orientation": "portrait", "size": "40mm"}
    query = "device=grbl-servo&paper=a3&orientation=portrait&size=40mm"
    with serving(data, config_path=config) as bound:
        plan = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/plan?{query}")[1]
        gcode = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/download/gcode?{query}")
        body = {"job": job, "variant": 1, "plan": plan["digest"], "confirm": True, **setup}
        assert http_call(bound.port, "POST", "/api/robot/send", body)[0] == 200
        wait_until(lambda: status_of(bound.port).get("line", 0) >= 20, 10, "20 lines plotted")
        assert http_call(bound.port, "POST", "/api/robot/stop", {})[0] == 200
        wait_until(lambda: status_of(bound.port)["state"] == "stopped", 10, "the plotter stopped")
        stopped = status_of(bound.port)
    assert 0 < stopped["move"] < len(plan["preview"]["path_mm"]) - 1
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page, display = watched(browser, problems), watched(browser, problems)
        display.goto(bound.url + "display")
        sheet = display.locator("#sheet")
        expect(sheet).to_have_attribute("data-plan", plan["digest"])
        expect(sheet).to_have_attribute("data-vertex", str(stopped["move"]))
        expect(display.locator("#plan-words")).to_contain_text("40 × 40 mm")
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#chosen-mark")).to_be_visible()
        expect(page.locator("#device-text")).to_contain_text("150 × 150 mm")  # the page's
        expect(page.locator("#resume")).to_be_enabled()
        page.click("#resume")
        expect(page.locator("#confirm-title")).to_have_text("Resume the drawing on the plotter?")
        expect(page.locator("#confirm-text")).to_contain_text("on a3 portrait, 40 mm")
        page.click("#confirm-draw")
        expect(page.locator("#send-text")).to_contain_text("Finished variant 1", timeout=30_000)
        assert status_of(bound.port)["setup"] == setup
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode[1])))
    assert problems == []


def _more_options_for(
    browser: Any, url: str, photo: Path, variants: int, problems: list[str]
) -> Any:
    """A page with ``photo`` uploaded, ``variants`` chosen and "More options" open."""
    page = browser.new_page(viewport={"width": 1280, "height": 960})
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    page.goto(url)
    page.set_input_files("#photo-input", str(photo))
    page.wait_for_selector("#photo-preview", state="visible")
    page.select_option("#variants", str(variants))
    page.click("#more summary")
    return page


def test_the_artists_options_reach_the_job_and_its_curve(
    tmp_path: Path, astronaut_png: Path
) -> None:
    problems: list[str] = []
    with serving(tmp_path / "data") as bound, chromium() as browser:
        page = _more_options_for(browser, bound.url, astronaut_png, 1, problems)
        # the table's labels and the server's own size as the size's default
        expect(page.locator("#artist-options")).to_contain_text("White cut-off")
        expect(page.locator("#size")).to_have_value("150")
        expect(page.locator("#points-exact")).to_have_attribute("max", "100000")
        page.fill("#points-exact", "2500")  # any count up to the server's limit
        page.fill("#max-size", "300")
        page.fill("#seed", "2026")
        page.fill("#contrast", "1.5")
        page.fill("#pen", "0.3")
        page.fill("#size", "120")
        page.click("#generate")
        expect(page.locator(".variant")).to_have_count(1, timeout=60_000)
        job = page.url.split("job=")[1]
        status, record = http_call(bound.port, "GET", f"/api/jobs/{job}")
        assert status == 200
        status, curve = http_call(bound.port, "GET", f"/api/jobs/{job}/variants/1/download/json")
        assert status == 200
        for params in (record["params"], curve["params"]):
            assert params["contrast"] == 1.5 and params["pen_mm"] == 0.3
            assert params["size_mm"] == 120.0 and params["points"] == 2500
        assert curve["drawing"]["size_mm"] == 120.0 and curve["drawing"]["pen_mm"] == 0.3
        # its drawing is planned at its size, with its pen
        page.click(".variant[data-variant='1']")
        page.click("#choose")
        expect(page.locator("#plan-text")).to_contain_text("with a 0.3 mm pen")
        expect(page.locator("#plan-text")).to_contain_text("120 mm")
        # opened again, the form shows what it was made with
        page.reload()
        expect(page.locator("#contrast")).to_have_value("1.5")
        expect(page.locator("#pen")).to_have_value("0.3")
        expect(page.locator("#size")).to_have_value("120")
        expect(page.locator("#points-exact")).to_have_value("2500")


def test_the_variants_are_spread_over_the_looks_and_each_card_names_its_own(
    tmp_path: Path, astronaut_png: Path
) -> None:
    """The style "By the points" spreads four variants over the three looks in turn, each card
    tagged with its look and its curve made in it; "Outlined" is one of the choices."""
    problems: list[str] = []
    with serving(tmp_path / "data") as bound, chromium() as browser:
        page = _more_options_for(browser, bound.url, astronaut_png, 4, problems)
        expect(page.locator("#style option")).to_have_text(
            ["By the points", "Open skin", "Engraved skin", "Outlined"]
        )
        page.fill("#points-exact", "1200")
        page.fill("#max-size", "300")
        page.click("#generate")
        expect(page.locator(".variant")).to_have_count(4, timeout=120_000)
        job = page.url.split("job=")[1]
        for k, look in enumerate(("open", "engraved", "outlined", "open"), start=1):
            card = page.locator(f".variant[data-variant='{k}'] .style-tag")
            expect(card).to_have_text(look)
            status, curve = http_call(
                bound.port, "GET", f"/api/jobs/{job}/variants/{k}/download/json"
            )
            assert status == 200 and curve["params"]["style"] == look
    assert problems == []


# issue 28: a day at the booth


def sitter(data: Path, n: int, name: str) -> str:
    """A finished job (two small rings, the first chosen) whose photo is called ``name``."""
    import json

    job = finished_job(data, n, chosen=1)
    path = data / "jobs" / job / "job.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "photo_name": name}))
    return job


def watched(browser: Any, problems: list[str], **options: Any) -> Any:
    """A new page whose script errors and refused resources are kept in ``problems``."""
    page = browser.new_page(viewport={"width": 1280, "height": 960}, **options)
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    page.on(
        "console",
        lambda msg: problems.append(f"console: {msg.text}") if msg.type == "error" else None,
    )
    return page


def test_a_reload_or_a_restart_offers_resume_and_new_sheet_where_it_stopped(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    import re as regex

    fake = make_fake_ur(run_polls=2, program_polls={1: 10**9})  # the second runs until stopped
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = sitter(data, 1, "anna.png")
    problems: list[str] = []
    with chromium() as browser:
        with serving(data, config_path=config) as bound:
            page = watched(browser, problems)
            page.goto(f"{bound.url}?job={job}")
            expect(page.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: ready")
            expect(page.locator("#send")).to_be_enabled()
            page.click("#send")
            page.click("#confirm-draw")
            wait_until(lambda: len(fake.programs) >= 2, 20, "the second program at the robot")
            expect(page.locator("#send-text")).to_contain_text("program 2 of 3")
            page.click("#stop")
            expect(page.locator("#send-text")).to_contain_text("Stopped after")
            sent = len(fake.programs)
            page.reload()  # the page forgets; the server does not
            expect(page.locator("#resume")).to_be_visible()
            expect(page.locator("#new-sheet")).to_be_visible()
            expect(page.locator("#send")).to_be_hidden()  # never sent again from the start
            stopped = page.locator("#send-text")
            expect(stopped).to_contain_text(regex.compile(r"at vertex 100 of \d+ \(\d+ %\)"))
            expect(stopped).to_contain_text("left to draw")
            expect(page.locator("#send-fill")).not_to_have_attribute("style", "width: 100%;")
            expect(page.locator(f".job[data-job='{job}'] .robot-tag")).to_have_text(
                regex.compile(r"^stopped at vertex 100 of")
            )
            # the New sheet asks first; cancelled, nothing is sent
            page.click("#new-sheet")
            expect(page.locator("#confirm-send")).to_be_visible()
            page.keyboard.press("Escape")
            expect(page.locator("#confirm-send")).to_be_hidden()
            assert len(fake.programs) == sent
            page.close()  # before its server goes (its stream would try again)
        fake.program_polls = {}
        with serving(data, config_path=config) as bound:  # a restarted server
            page = watched(browser, problems)
            page.goto(f"{bound.url}?job={job}")
            expect(page.locator("#send-text")).to_contain_text("Stopped at vertex 100 of")
            expect(page.locator("#booth-unfinished")).to_contain_text("Stopped: anna.png")
            expect(page.locator("#send")).to_be_hidden()
            page.click("#resume")
            expect(page.locator("#confirm-text")).to_contain_text("From vertex 100 of")
            page.click("#confirm-draw")
            expect(page.locator("#send-text")).to_contain_text("Finished variant 1")
            expect(page.locator("#send-text")).to_contain_text("3 of 3 programs")
            expect(page.locator(f".job[data-job='{job}'] .robot-tag")).to_have_text("drawn")
    assert b"resume at vertex 100" in fake.programs[sent]
    # each vertex once: the first program ran to its end, the resume and the rest after it
    heads = [regex.search(rb"vertices (\d+)\.\.(\d+) of (\d+)", p) for p in fake.programs]
    ran = [(int(m[1]), int(m[2])) for k, m in enumerate(heads) if m and (k == 0 or k >= sent)]
    assert ran[0] == (1, 100) and ran[1][0] == 101 and ran[-1][1] == int(heads[0][3])
    assert all(a[1] + 1 == b[0] for a, b in itertools.pairwise(ran)), ran
    assert problems == []


def test_a_second_tab_sees_the_same_robot_state(tmp_path: Path, make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={1: 10**9})
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = sitter(data, 1, "anna.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        tabs = [watched(browser, problems) for _ in range(2)]
        for tab in tabs:
            tab.goto(f"{bound.url}?job={job}")
            expect(tab.locator("#send")).to_be_enabled()
        tabs[0].click("#send")
        tabs[0].click("#confirm-draw")
        wait_until(lambda: len(fake.programs) >= 2, 20, "the second program at the robot")
        for tab in tabs:  # the other tab did nothing, and shows the same
            expect(tab.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: drawing")
            expect(tab.locator("#send-text")).to_contain_text("program 2 of 3")
            expect(tab.locator("#stop")).to_be_visible()
        tabs[1].click("#stop")  # stopped from the other tab
        for tab in tabs:
            expect(tab.locator("#send-text")).to_contain_text("at vertex 100 of")
            expect(tab.locator("#resume")).to_be_visible()
            expect(tab.locator("#send")).to_be_hidden()
    assert problems == []


def test_a_queued_second_sitter_waits_for_sheet_ready(tmp_path: Path, make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)  # one program each
    data = tmp_path / "data"
    first, second = sitter(data, 1, "anna.png"), sitter(data, 2, "ravi.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page = watched(browser, problems)
        for job, place in ((first, 1), (second, 2)):
            page.goto(f"{bound.url}?job={job}")
            page.click("#queue-job")
            expect(page.locator("#queued-text")).to_contain_text(f"number {place} of {place}")
            expect(page.locator("#send")).to_be_hidden()  # in the queue: drawn in its turn
        expect(page.locator("#booth-next-text")).to_contain_text("Next: anna.png")
        expect(page.locator(f".job[data-job='{second}'] .robot-tag")).to_have_text(
            "waiting, number 2"
        )
        # queued, it cannot be deleted
        page.once("dialog", lambda dialog: dialog.accept())
        page.click("#delete-job")
        expect(page.locator("#error-text")).to_contain_text("in the drawing queue (number 2)")
        problems.remove(  # that refusal, as the browser logs it
            "console: Failed to load resource: the server responded with a status of 409 (Conflict)"
        )
        assert fake.programs == []  # nobody said "Sheet ready"
        page.click("#sheet-ready")
        expect(page.locator(f".job[data-job='{first}'] .robot-tag")).to_have_text("drawn")
        # the first is drawn; the second waits for a new sheet, and nothing more is sent
        expect(page.locator("#booth-next-text")).to_contain_text("Next: ravi.png")
        expect(page.locator("#robot-badge")).to_have_text(
            "Robot 127.0.0.1: waiting for a new sheet"
        )
        expect(page.locator("#queued-text")).to_contain_text("number 1 of 1. It is next")
        assert len(fake.programs) == 1
        page.click("#sheet-ready")
        expect(page.locator(f".job[data-job='{second}'] .robot-tag")).to_have_text("drawn")
        expect(page.locator("#booth")).to_be_hidden()  # nothing waits, nothing unfinished
        expect(page.locator("#send")).to_have_text("Draw again on a new sheet…")
        assert len(fake.programs) == 2
    assert problems == []


def test_a_new_sheet_confirmed_over_a_sheet_drawn_on_since_is_refused(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # one tab's "Draw it on a new sheet?" was about anna's finished sheet; meanwhile another
    # tab drew ravi on a new one; the first tab's confirmation drew mei over ravi's drawing
    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)  # one program each
    data = tmp_path / "data"
    anna, ravi, mei = (
        sitter(data, n, f"{who}.png") for n, who in enumerate(("anna", "ravi", "mei"), 1)
    )
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page, tab = watched(browser, problems), watched(browser, problems)
        page.goto(f"{bound.url}?job={anna}")
        page.click("#send")
        page.click("#confirm-draw")
        expect(page.locator(f".job[data-job='{anna}'] .robot-tag")).to_have_text("drawn")
        page.goto(f"{bound.url}?job={mei}")
        page.click("#send")
        expect(page.locator("#confirm-warning")).to_contain_text("anna.png's drawing on it")
        tab.goto(f"{bound.url}?job={ravi}")
        tab.click("#send")
        tab.click("#confirm-draw")  # the new sheet is in: ravi drawn on it
        expect(tab.locator(f".job[data-job='{ravi}'] .robot-tag")).to_have_text("drawn")
        sent = len(fake.programs)
        page.click("#confirm-draw")  # the dialog opened before, about anna's sheet
        expect(page.locator("#error-text")).to_contain_text(
            "the sheet on the robot changed since this was confirmed (ravi.png's drawing is on it"
        )
        problems.remove(  # that refusal, as the browser logs it
            "console: Failed to load resource: the server responded with a status of 409 (Conflict)"
        )
        assert len(fake.programs) == sent
        page.click("#send")  # asked again, about the sheet there now: drawn
        expect(page.locator("#confirm-warning")).to_contain_text("ravi.png's drawing on it")
        page.click("#confirm-draw")
        expect(page.locator(f".job[data-job='{mei}'] .robot-tag")).to_have_text("drawn")
        assert len(fake.programs) == sent + 1
    assert problems == []


def test_a_robot_in_a_protective_stop_is_said_so_and_offered_nothing(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # the badge said "ready", Send and Sheet ready were offered, and the robot refused them
    fake = make_fake_ur(run_polls=2, safety="PROTECTIVE_STOP")
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)
    data = tmp_path / "data"
    anna, ravi = sitter(data, 1, "anna.png"), sitter(data, 2, "ravi.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page, display = watched(browser, problems), watched(browser, problems)
        display.goto(f"{bound.url}display")
        page.goto(f"{bound.url}?job={anna}")
        expect(page.locator("#robot-badge")).to_have_text(
            "Robot 127.0.0.1: in a protective stop", timeout=15_000
        )
        expect(page.locator("#send")).to_be_disabled()
        expect(page.locator("#send-text")).to_contain_text("clear it on the teach pendant")
        expect(display.locator("#caption")).to_have_text(
            "The robot is in a protective stop: the operator will see to it"
        )
        page.goto(f"{bound.url}?job={ravi}")
        page.click("#queue-job")  # queued for when it is ready
        expect(page.locator("#booth-next-text")).to_contain_text("once the robot is ready")
        expect(page.locator("#sheet-ready")).to_be_disabled()
        fake.safety = "NORMAL"  # cleared on the pendant
        expect(page.locator("#robot-badge")).to_have_text(
            "Robot 127.0.0.1: waiting for a new sheet", timeout=15_000
        )
        expect(page.locator("#sheet-ready")).to_be_enabled()
        page.click("#sheet-ready")
        expect(page.locator(f".job[data-job='{ravi}'] .robot-tag")).to_have_text("drawn")
        assert len(fake.programs) == 1
    assert problems == []


def robot_and_plotter(path: Path, robot: FakeUR, grbl: Any) -> Path:
    """A booth's configuration at ``path`` with both the fake robot (one program a ring) and
    the fake GRBL plotter."""
    config = booth_config(path, robot, max_moves=1000)
    config.write_text(config.read_text() + f'\n[plotter]\nport = "{grbl.port}"\ntimeout = 2.0\n')
    return config


def test_the_robots_queue_stays_shown_and_served_while_the_pages_follow_the_plotter(
    tmp_path: Path, make_fake_ur: Any, make_fake_grbl: Any
) -> None:
    # the pages follow one device: after a drawing on the plotter, the robot's queue, its
    # next and Sheet ready were gone from every page (and a stale Sheet ready did nothing)
    robot = make_fake_ur(run_polls=2)
    grbl = make_fake_grbl(line_time=0.001)
    config = robot_and_plotter(tmp_path / "both.toml", robot, grbl)
    data = tmp_path / "data"
    anna, ravi = sitter(data, 1, "anna.png"), sitter(data, 2, "ravi.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page, tab = watched(browser, problems), watched(browser, problems)
        tab.goto(f"{bound.url}?job={ravi}")
        tab.click("#queue-job")
        expect(tab.locator("#booth-next-text")).to_contain_text("Next: ravi.png")
        page.goto(f"{bound.url}?job={anna}")
        page.select_option("#device", "grbl-servo")
        expect(page.locator("#send")).to_have_text("Send to plotter")
        page.click("#send")
        page.click("#confirm-draw")
        for screen in (page, tab):
            expect(screen.locator("#robot-badge")).to_have_text(f"Plotter {grbl.port}: ready")
            expect(screen.locator("#booth-next-text")).to_contain_text("Next: ravi.png")
        expect(tab.locator("#queued-text")).to_contain_text("number 1 of 1. It is next")
        tab.click("#sheet-ready")
        expect(tab.locator(f".job[data-job='{ravi}'] .robot-tag")).to_have_text("drawn")
        assert len(robot.programs) == 1
        for screen in (page, tab):
            screen.reload()
            expect(screen.locator("#booth")).to_be_hidden()  # nothing waits now
    assert problems == []


def test_a_drawing_is_stopped_from_any_page_and_a_double_click_asks_once(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # Stop was offered only on the page of the portrait being drawn; a double-clicked Sheet
    # ready drew once but left a red "the robot is drawing" refusal on the page
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})  # the first runs until stopped
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)
    data = tmp_path / "data"
    anna, ravi = sitter(data, 1, "anna.png"), sitter(data, 2, "ravi.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page = watched(browser, problems)
        page.goto(f"{bound.url}?job={anna}")
        page.click("#queue-job")
        expect(page.locator("#booth-next-text")).to_contain_text("Next: anna.png")
        page.dblclick("#sheet-ready")
        expect(page.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: drawing")
        expect(page.locator("#error-text")).to_be_hidden()  # asked once: no 409 (problems)
        expect(page.locator("#stop")).to_be_visible()
        expect(page.locator("#stop-drawing")).to_be_hidden()  # its own page has its Stop
        fresh = watched(browser, problems)  # a tab with no portrait open: its Stop is here
        fresh.goto(bound.url)
        expect(fresh.locator("#stop-drawing")).to_be_visible()
        fresh.close()
        page.goto(f"{bound.url}?job={ravi}")  # the next sitter's page
        expect(page.locator("#stop")).to_be_hidden()
        page.click("#stop-drawing")
        expect(page.locator("#robot-badge")).not_to_have_text("Robot 127.0.0.1: drawing")
        expect(page.locator(f".job[data-job='{anna}'] .robot-tag")).to_contain_text("stopped")
        expect(page.locator("#stop-drawing")).to_be_hidden()
        expect(page.locator("#error-text")).to_be_hidden()
        assert fake.state == "STOPPED" and "stop" in fake.commands
        assert sum(1 for p in fake.programs if not p.startswith(b"def chitrakar_lift")) == 1
    assert problems == []


def test_each_device_is_offered_only_what_it_takes_while_the_other_is_followed(
    tmp_path: Path, make_fake_ur: Any, make_fake_grbl: Any
) -> None:
    # while the pages followed the robot, the plotter's unfinished drawing had no Resume on
    # any page (its book was in the plotter's status only); while the plotter drew, the
    # robot's Send was offered and refused, 409
    robot = make_fake_ur(run_polls=2)
    grbl = make_fake_grbl(line_time=0.02)
    config = robot_and_plotter(tmp_path / "both.toml", robot, grbl)
    data = tmp_path / "data"
    anna, ravi = sitter(data, 1, "anna.png"), sitter(data, 2, "ravi.png")
    problems: list[str] = []
    with serving(data, config_path=config) as bound, chromium() as browser:
        page, tab = watched(browser, problems), watched(browser, problems)
        page.goto(f"{bound.url}?job={anna}")
        page.select_option("#device", "grbl-servo")
        expect(page.locator("#send")).to_have_text("Send to plotter")
        page.click("#send")
        page.click("#confirm-draw")
        tab.goto(f"{bound.url}?job={ravi}")  # the robot's portrait, while the plotter draws
        expect(tab.locator("#send")).to_be_disabled()
        expect(tab.locator("#send-text")).to_contain_text("The plotter is drawing")
        page.click("#stop")
        expect(page.locator("#resume")).to_be_visible()
        assert send_to_robot(bound.port, ravi, 1) == 200  # the pages follow the robot now
        expect(tab.locator(f".job[data-job='{ravi}'] .robot-tag")).to_have_text("drawn")
        page.reload()
        page.select_option("#device", "grbl-servo")
        expect(page.locator("#resume")).to_be_enabled()  # the plotter's book, still shown
        expect(page.locator("#send-text")).to_contain_text("Stopped on the plotter at line")
        page.click("#resume")
        page.click("#confirm-draw")
        expect(page.locator("#send-text")).to_contain_text("Finished", timeout=60_000)
    assert problems == []


def test_an_unreachable_robot_is_said_so(tmp_path: Path, make_fake_ur: Any) -> None:
    gone = make_fake_ur()
    config = booth_config(tmp_path / "robot.toml", gone)
    gone.close()  # nothing listens there
    job = sitter(tmp_path / "data", 1, "anna.png")
    problems: list[str] = []
    with serving(tmp_path / "data", config_path=config) as bound, chromium() as browser:
        page = watched(browser, problems)
        page.goto(f"{bound.url}?job={job}")
        expect(page.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: unreachable")
        page.click("#send")
        page.click("#confirm-draw")
        expect(page.locator("#send-text")).to_contain_text("never connected, so nothing was drawn")
        expect(page.locator("#send")).to_be_visible()  # nothing drawn: it may be sent again
    assert problems == []


# issue 28's "Done when": the booth's day, on the real ``chitrakar serve``


class SnapshotCamera:
    """An HTTP snapshot camera on 127.0.0.1 (:class:`fake_camera.CameraServer`): each request
    for ``/snapshot.jpg`` gets the JPEG of whoever sits in front of it (``sitter``)."""

    def __init__(self) -> None:
        from fake_camera import CameraServer

        self.server = CameraServer()
        self.sitter = b""
        self.server.routes["/snapshot.jpg"] = lambda h: h.reply(self.sitter)
        self.url = self.server.url("/snapshot.jpg")
        self._thread = threading.Thread(
            target=self.server.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True
        )
        self._thread.start()

    def sit(self, photo: Any) -> None:
        """The next photo taken: ``photo`` (an RGB or grey array)."""
        from fake_camera import encode

        self.sitter = encode(photo)

    def close(self) -> None:
        self.server.release.set()
        self.server.shutdown()
        self.server.server_close()
        self._thread.join(10)


class StudioProcess:
    """``chitrakar serve`` as a process of its own on a fixed port, so that it can be killed
    (SIGKILL: no shutdown of any kind) and started again on the same port and data folder."""

    def __init__(self, data: Path, config: Path, camera: str, logs: Path) -> None:
        import socket

        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = int(sock.getsockname()[1])
        self.url = f"http://127.0.0.1:{self.port}/"
        self.args = [
            *("serve", "--host", "127.0.0.1", "--port", str(self.port)),
            *("--data", str(data), "--config", str(config), "--camera", camera),
        ]
        self.logs = logs
        self.starts = 0
        self.proc: Any = None

    def start(self) -> None:
        import subprocess
        import sys

        from _harness import process_ended

        self.starts += 1
        out = (self.logs / f"serve-{self.starts}.log").open("wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "chitrakar", *self.args], stdout=out, stderr=subprocess.STDOUT
        )
        out.close()

        def answers() -> bool:
            try:
                return http_call(self.port, "GET", "/api/info")[0] == 200
            except OSError:
                return False

        wait_until(answers, 60, "chitrakar serve to answer", unless=process_ended(self.proc))

    def kill(self) -> None:
        import signal

        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except Exception:
                self.proc.kill()
                self.proc.wait(10)

    def log(self) -> str:
        return "\n".join(p.read_text(errors="replace") for p in sorted(self.logs.glob("*.log")))


def booth_sitters() -> list[Any]:
    """Five different sitters (two of them grey or cropped) and a photo with nobody in it."""
    import matplotlib.cbook
    import numpy as np
    import skimage.data

    astronaut = np.asarray(skimage.data.astronaut())
    with matplotlib.cbook.get_sample_data("grace_hopper.jpg") as file, Image.open(file) as image:
        hopper = np.asarray(image.convert("RGB"))
    return [
        astronaut,
        hopper,
        np.asarray(skimage.data.camera()),  # grey
        astronaut[:, ::-1][40:, 20:480],  # mirrored and cropped
        hopper[60:, 40:-40],  # closer
    ]


def program_owner(program: bytes, scripts: dict[str, set[bytes]]) -> str | None:
    """The job whose URScript holds every pose ``program`` draws through (None: a lift)."""
    poses = set(re.findall(rb"movep\(p\[([^\]]+)\]", program))
    if not poses:
        return None
    owners = [job for job, known in scripts.items() if poses <= known]
    assert len(owners) == 1, (owners, program[:200])
    return owners[0]


def status_of(port: int) -> dict[str, Any]:
    """``GET /api/robot`` of the Studio on ``port``."""
    status, robot = http_call(port, "GET", "/api/robot")
    assert status == 200, robot
    return robot  # type: ignore[no-any-return]


def clock_text(seconds: float) -> str:
    """A time as the page's ``clock`` (words.js) says it: m:ss, to the nearest second."""
    s = animate.whole_seconds(seconds)
    if s >= 3600:
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"
    return f"{s // 60}:{s % 60:02d}"


def paused_stopped_killed_and_resumed(
    studio: StudioProcess, fake: FakeUR, screens: tuple[Any, Any], display: Any, name: str
) -> tuple[int, int]:
    """The drawing under way (its second program held at the robot): paused (the time left
    stands still), played, stopped, the server killed and started again, every page reloaded,
    and resumed from the second tab. Returns the vertex it stopped at and the number of
    programs the robot had received before the resume."""
    page, tab = screens
    port = studio.port
    page.click("#pause")
    for screen in screens:
        expect(screen.locator("#send-text")).to_contain_text("Paused variant 1")
    expect(display.locator("#caption")).to_contain_text("Paused at")
    wait_until(lambda: fake.state == "PAUSED", 10, "the robot paused")
    begun = status_of(port)
    # the status goes on being pushed while paused (its elapsed time), the time left stands
    wait_until(lambda: status_of(port)["elapsed_s"] > begun["elapsed_s"] + 0.5, 20, "a status")
    paused = status_of(port)
    left = f"about {clock_text(paused['left_s'])} left"
    for screen in screens:
        expect(screen.locator("#send-text")).to_contain_text(left)
        expect(screen.locator("#robot-badge")).to_have_text("Robot 127.0.0.1: paused")
    expect(display.locator("#caption")).to_contain_text(left)
    wait_until(lambda: status_of(port)["elapsed_s"] > paused["elapsed_s"] + 1.5, 20, "a status")
    later = status_of(port)
    assert later["paused"] and later["paused_by"] == "studio", later
    assert (later["move"], later["left_s"]) == (paused["move"], paused["left_s"]), (paused, later)
    for screen in screens:  # after several more statuses
        expect(screen.locator("#send-text")).to_contain_text(left)
    expect(display.locator("#caption")).to_contain_text(left)
    tab.click("#pause")  # Play, from the other tab
    for screen in screens:
        expect(screen.locator("#send-text")).to_contain_text("Drawing variant 1")
    wait_until(lambda: status_of(port)["left_s"] < paused["left_s"], 20, "the time left to run")

    page.click("#stop")
    wait_until(lambda: status_of(port)["state"] == "stopped", 20, "the drawing stopped")
    stopped = status_of(port)
    where = f"vertex {stopped['move']:,} of {stopped['moves']:,}"
    expect(page.locator("#send-text")).to_contain_text("Stopped after")
    for screen in screens:
        expect(screen.locator("#send-text")).to_contain_text(f"at {where}")
        expect(screen.locator("#resume")).to_be_visible()
    expect(display.locator("#caption")).to_contain_text("Stopped at")

    studio.kill()  # no shutdown: what the Studio knows is what it had written
    for screen in screens:
        expect(screen.locator("#robot-badge")).to_have_text("Reconnecting to the Studio…")
    expect(display.locator("#caption")).to_have_text("Reconnecting to the Studio…")
    studio.start()
    for screen in (*screens, display):
        screen.reload()
    for screen in screens:
        expect(screen.locator("#send-text")).to_contain_text(f"Stopped at {where}")
        expect(screen.locator("#booth-unfinished")).to_contain_text(f"Stopped: {name}")
        expect(screen.locator("#resume")).to_be_visible()
        expect(screen.locator("#send")).to_be_hidden()
    # the display says a drawing waits to be resumed (not "waiting for the next portrait")
    expect(display.locator("#caption")).to_have_text(
        "A drawing was stopped: it goes on once the operator resumes it"
    )
    fake.program_polls = {}
    before = len(fake.programs)
    tab.click("#resume")
    expect(tab.locator("#confirm-text")).to_contain_text(f"From {where}")
    tab.click("#confirm-draw")
    return int(stopped["move"]), before


@pytest.mark.slow
def test_a_day_at_the_booth_five_sitters_drawn_in_order_one_resumed_after_a_kill(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    import skimage.data

    # the robot: short programs, each run for a few polls, one held at each drawing until the
    # test lets it go (a checkpoint: every screen shows the same drawing under way); it
    # streams where its arm is, as a UR does, so the resume looks for the arm
    fake = make_fake_ur(run_polls=3, stream_state=True, stream_poses=True)
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=500)
    camera = SnapshotCamera()
    logs = tmp_path / "logs"
    logs.mkdir()
    studio = StudioProcess(tmp_path / "data", config, camera.url, logs)
    names = ["Asha", "Ravi", "Mei", "Tomas", "Noor"]
    problems: list[str] = []
    scripts: dict[str, set[bytes]] = {}
    jobs: list[str] = []
    try:
        studio.start()
        with chromium() as browser:
            page, tab = watched(browser, problems), watched(browser, problems)
            page.set_viewport_size({"width": 1280, "height": 900})
            display = watched(browser, problems)
            screens = (page, tab)

            def same_everywhere(badge: str, caption: str) -> None:
                for screen in screens:
                    expect(screen.locator("#robot-badge")).to_have_text(f"Robot 127.0.0.1: {badge}")
                expect(display.locator("#caption")).to_contain_text(caption)

            page.goto(studio.url)
            tab.goto(studio.url)
            display.goto(studio.url + "display")
            same_everywhere("ready", "Waiting for the next portrait")
            expect(page.locator("#take-photo")).to_be_visible()
            page.click("#more summary")

            # -- the sitters: camera, variants, choice, queue; and a photo of nobody --
            photos = booth_sitters()
            for k, photo in enumerate([*photos[:3], None, *photos[3:]]):
                page.click("#next-sitter")
                expect(page.locator("#gallery-card")).to_be_hidden()
                camera.sit(skimage.data.coffee() if photo is None else photo)
                if photo is not None:
                    page.fill("#sitter-name", names[len(jobs)])
                page.click("#take-photo")
                expect(page.locator("#photo-name")).to_have_text(
                    re.compile(r"^camera-\d{4}-\d\d-\d\d-\d{6}\.jpg$")
                )
                page.select_option("#points", "2000")
                page.select_option("#variants", "2")
                page.fill("#max-size", "300")
                page.fill("#seed", str(2026 + k))
                page.click("#generate")
                if photo is None:  # a cup of coffee: refused, nothing to choose or queue
                    expect(page.locator("#error-text")).to_contain_text(
                        "No face found", timeout=120_000
                    )
                    expect(page.locator("#gallery-card")).to_be_hidden()
                    assert len(status_of(studio.port)["queue"]) == len(jobs)
                    continue
                expect(page.locator(".variant")).to_have_count(2, timeout=120_000)
                expect(page.locator("#progress-text")).to_have_text("2 variants ready")
                jobs.append(page.url.split("job=")[1])
                page.click(".variant[data-variant='1']")
                page.click("#choose")
                expect(page.locator("#chosen-mark")).to_be_visible()
                expect(page.locator("#queue-job")).to_be_enabled()
                page.click("#queue-job")
                place = len(jobs)
                expect(page.locator("#queued-text")).to_contain_text(f"number {place} of {place}")
                for screen in screens:
                    expect(screen.locator("#booth-next-text")).to_contain_text("Next: Asha")
            queue = status_of(studio.port)["queue"]
            assert [q["job"] for q in queue] == jobs, queue
            assert [q["name"] for q in queue] == names, queue
            # the other tab, loaded before any of them was made, lists them as they are queued
            for k, job in enumerate(jobs):
                expect(tab.locator(f".job[data-job='{job}'] .robot-tag")).to_have_text(
                    f"waiting, number {k + 1}"
                )
            # the display names who is next (the first in the queue)
            same_everywhere("waiting for a new sheet", f"Next: {names[0]}, once a new sheet is in")
            assert fake.programs == []  # nobody said "Sheet ready"
            for job in jobs:
                status, script = http_call(
                    studio.port, "GET", f"/api/jobs/{job}/variants/1/download/urscript"
                )
                assert status == 200
                scripts[job] = set(re.findall(rb"movep\(p\[([^\]]+)\]", script.encode()))

            # -- the robot draws them in the queue's order, each after "Sheet ready" --
            stopped_at, resumed_from = 0, 0
            for k, job in enumerate(jobs):
                for screen in screens:  # both follow the portrait at the robot
                    screen.goto(f"{studio.url}?job={job}")
                    expect(screen.locator("#booth-next-text")).to_contain_text(f"Next: {names[k]}")
                held = len(fake.programs) + (1 if k == 2 else 0)  # the third: its second
                fake.program_polls = {held: 10**9}
                (page if k % 2 == 0 else tab).click("#sheet-ready")
                wait_until(
                    lambda n=held: len(fake.programs) > n, 30, "the program held at the robot"
                )
                programs = status_of(studio.port)["programs"]
                for screen in screens:
                    expect(screen.locator("#send-text")).to_contain_text("Drawing variant 1")
                    expect(screen.locator("#send-text")).to_contain_text(
                        f"program {2 if k == 2 else 1} of {programs}"
                    )
                same_everywhere("drawing", "Drawing:")
                if k == 2:
                    stopped_at, resumed_from = paused_stopped_killed_and_resumed(
                        studio, fake, screens, display, names[k]
                    )
                    # the arm was found where the stop left it (its pose, not only the books)
                    for screen in screens:
                        expect(screen.locator("#send-text")).to_contain_text(
                            "(resumed: the arm stands"
                        )
                else:
                    fake.program_polls = {}
                for screen in screens:
                    expect(screen.locator("#send-text")).to_contain_text("Finished variant 1")
                    expect(screen.locator(f".job[data-job='{job}'] .robot-tag")).to_have_text(
                        "drawn"
                    )
                expect(display.locator("#caption")).to_contain_text("Finished in")

            for screen in screens:
                screen.reload()
                for job in jobs:
                    expect(screen.locator(f".job[data-job='{job}'] .robot-tag")).to_have_text(
                        "drawn"
                    )
                expect(screen.locator("#booth")).to_be_hidden()  # nothing waits, nothing left
            robot = status_of(studio.port)
            assert robot["queue"] == [] and robot["unfinished"] == [], robot
            assert set(robot["drawn"]) == set(jobs), robot
    except BaseException:
        print(studio.log())
        raise
    finally:
        studio.stop()
        camera.close()

    # the robot drew them in the queue's order, each drawing its own job's programs
    owners = [program_owner(p, scripts) for p in fake.programs]
    drawn_in = [job for job, _ in itertools.groupby(o for o in owners if o is not None)]
    assert drawn_in == jobs, (drawn_in, jobs)
    # the third resumed where it stopped: what it had drawn, then the rest, each vertex once
    third = [k for k, o in enumerate(owners) if o == jobs[2]]
    assert b"resume at vertex %d" % stopped_at in fake.programs[resumed_from]
    held = third[1]  # stopped in it: its vertices were never acknowledged
    completed = spans([fake.programs[k] for k in third if k < held])
    resumed = spans([fake.programs[k] for k in third if k >= resumed_from])
    ran = completed + resumed
    total = int(re.search(rb"vertices \d+\.\.\d+ of (\d+)", fake.programs[third[0]])[1])
    assert completed[-1][1] == stopped_at and resumed[0][0] == stopped_at + 1, ran
    assert ran[0][0] == 1 and ran[-1][1] == total, ran
    assert all(a[1] + 1 == b[0] for a, b in itertools.pairwise(ran)), ran
    # the killed server's streams broke off and their reconnections were refused: nothing else
    cut_off = re.compile(
        "^console: Failed to load resource: "
        r"net::ERR_(INCOMPLETE_CHUNKED_ENCODING|CONNECTION_REFUSED)$"
    )
    assert [p for p in problems if not cut_off.match(p)] == [], problems
