"""Shared fixtures: small real photos from installed packages, written in several formats; the
CLI run in-process (``cli``); the fake UR controller and the fake GRBL (``make_fake_ur``,
``make_fake_grbl``), closed after the test; the fake camera (``server``, and
``quiet_camera_environment``: no credentials from the environment); ``curve_json``, a
portrait's curve for the plan, send and plot commands; the Studio of a test module (``client``
on ``data_dir``, with ``done_job`` and ``chosen_job``); the hostile-input cases' inputs
(``scripts``, planned URScript; ``first_run`` / ``curve_dir``, a finished small portrait).

Markers (registered in pyproject.toml): ``browser`` (a real Chromium), ``subprocess`` (spawns
``chitrakar`` or a Python that imports it), ``slow`` (more than a few seconds here); ``make
test-fast`` leaves all three out.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
import skimage.data
from _harness import (
    LOCAL,
    SMALL_PORTRAIT,
    follow,
    png,
    run_cli,
    snapshot,
    upload,
    wobbly_ring,
    write_curve,
)
from fake_camera import (
    ASTRONAUT,
    FRAMES,
    GARBAGE,
    LOGIN,
    PASSWORD,
    SNAP,
    SNAP_PNG,
    THUMBED,
    CameraServer,
    basic,
    broken_off,
    cut,
    digest,
    encode,
    endless,
    flaky,
    foscam,
    multipart,
    slow,
    stream,
    trickle,
)
from fake_grbl import FakeGrbl
from fake_ur import FakeUR
from PIL import Image

from chitrakar.cli import main
from chitrakar.photo import _http, camera

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

CliRun = Callable[[Sequence[str]], tuple[int, str, str]]

#: the package's docstring examples that take seconds (they run in ``make test``, not in
#: ``make test-fast``)
SLOW_DOCTESTS = {"chitrakar.curve.tour.solve_tour", "chitrakar.curve.uncross.uncross"}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark :data:`SLOW_DOCTESTS` slow (a docstring cannot carry a marker). Called with every
    item of the session, the package's doctests too."""
    for item in items:
        if isinstance(item, pytest.DoctestItem) and item.name in SLOW_DOCTESTS:
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> CliRun:
    """``cli(["plan", ...])`` runs chitrakar in this process: (exit status, stdout, stderr)."""
    return lambda args: run_cli(args, capsys)


@pytest.fixture
def make_fake_ur() -> Iterator[Callable[..., FakeUR]]:
    """``make_fake_ur(**options)``: a :class:`fake_ur.FakeUR` on 127.0.0.1, closed after the
    test (a test may make several, and close one itself)."""
    fakes: list[FakeUR] = []

    def make(**kwargs: Any) -> FakeUR:
        fakes.append(FakeUR(**kwargs))
        return fakes[-1]

    yield make
    for fake in fakes:
        fake.close()


@pytest.fixture
def make_fake_grbl() -> Iterator[Callable[..., FakeGrbl]]:
    """``make_fake_grbl(**options)``: a :class:`fake_grbl.FakeGrbl` on a pty, closed after the
    test."""
    fakes: list[FakeGrbl] = []

    def make(**kwargs: Any) -> FakeGrbl:
        fakes.append(FakeGrbl(**kwargs))
        return fakes[-1]

    yield make
    for fake in fakes:
        fake.close()


@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    return np.asarray(skimage.data.astronaut())


@pytest.fixture(scope="session")
def astronaut_png(tmp_path_factory: pytest.TempPathFactory, astronaut: np.ndarray) -> Path:
    path = tmp_path_factory.mktemp("photos") / "astronaut.png"
    Image.fromarray(astronaut).save(path)
    return path


@pytest.fixture(scope="session")
def rocket_png(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A photo with no person in it."""
    path = tmp_path_factory.mktemp("photos") / "rocket.png"
    Image.fromarray(skimage.data.rocket()).save(path)
    return path


def _save(image: Image.Image, path: Path) -> Path:
    image.save(path)
    return path


def compose_hard_photos(folder: Path, astronaut: np.ndarray) -> dict[str, Path]:
    """Photos of the kinds users bring, composed from the sample photos (issue 13).

    ``face64`` / ``face112``: face thumbnails; ``scene``: a 548 x 342 scene whose sitter's face
    is 37 px; ``lectern``: greyscale, a speaker (Grace Hopper, face ~100 px) behind a lectern
    in a 900 x 700 hall with a second person seated behind, where the selfie model sees no
    person on the whole photo. Also used by ``benchmarks/photos.py``.
    """
    from PIL import ImageDraw

    from chitrakar.photo import capture

    ast = Image.fromarray(astronaut)
    head = ast.crop((120, 30, 330, 240))
    scene = Image.fromarray(skimage.data.rocket()).resize((548, 342))
    scene.paste(ast.resize((200, 200), Image.Resampling.LANCZOS), (300, 120))
    hall = Image.new("RGB", (900, 700), (200, 200, 195))
    hall.paste(ast.resize((180, 180), Image.Resampling.LANCZOS), (120, 260))
    with Image.open(str(capture.sample_path("grace_hopper"))) as gh:
        hall.paste(gh.resize((256, 300), Image.Resampling.LANCZOS), (400, 150))
    draw = ImageDraw.Draw(hall)
    draw.rectangle((330, 390, 730, 700), fill=(70, 55, 40))  # the lectern hides the body
    draw.rectangle((300, 370, 760, 395), fill=(50, 40, 30))
    return {
        "face64": _save(head.resize((64, 64), Image.Resampling.LANCZOS), folder / "face64.png"),
        "face112": _save(head.resize((112, 112), Image.Resampling.LANCZOS), folder / "face112.jpg"),
        "scene": _save(scene, folder / "scene.png"),
        "lectern": _save(hall.convert("L"), folder / "lectern.png"),
    }


@pytest.fixture(scope="session")
def hard_photos(tmp_path_factory: pytest.TempPathFactory, astronaut: np.ndarray) -> dict[str, Path]:
    """:func:`compose_hard_photos`, once per session."""
    return compose_hard_photos(tmp_path_factory.mktemp("hard"), astronaut)


@pytest.fixture(scope="session")
def curve_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3,000-point portrait's curve.json (seed 2), for the plan, send and plot commands' tests
    (read, never changed: each test writes its files into its own folder)."""
    out = tmp_path_factory.mktemp("curve")
    main_args = [
        "portrait",
        "sample:camera",
        "-o",
        str(out),
        "-n",
        "3000",
        "--seed",
        "2",
        "--max-size",
        "400",
        "--no-stages",
        "-q",
    ]
    main(main_args)  # returns normally on success
    return out / "curve.json"


# -- the fake camera (fake_camera.py) --


@pytest.fixture
def server() -> Iterator[CameraServer]:
    """A :class:`fake_camera.CameraServer` on 127.0.0.1 with every route, shut down after the
    test."""
    srv = CameraServer()
    srv.routes.update(
        {
            "/snap.jpg": lambda h: h.reply(SNAP),
            "/snap.png": lambda h: h.reply(SNAP_PNG, "image/png"),
            "/tiny.jpg": lambda h: h.reply(encode(ASTRONAUT[::32, ::32])),
            "/basic.jpg": basic(PASSWORD),
            "/reserved.jpg": basic("p@ss:w/rd?"),
            "/digest.jpg": digest,
            "/cgi-bin/CGIProxy.fcgi": foscam,
            "/video.mjpg": multipart(stream(FRAMES)),
            "/nolength.mjpg": multipart(stream(FRAMES, content_length=False)),
            # the header's boundary has dashes, and the parts use it as the whole delimiter
            "/dashes.mjpg": multipart(stream(FRAMES, "--myboundary"), "--myboundary"),
            # RFC 2046: delimiter = "--" + boundary, here "----myboundary"
            "/rfc.mjpg": multipart(stream(FRAMES, "----myboundary", False), '"--myboundary"'),
            "/wrongboundary.mjpg": multipart(stream(FRAMES), "notused"),
            "/noboundary.mjpg": multipart(stream(THUMBED, content_length=False), None),
            "/thumbs.mjpg": multipart(stream(THUMBED, content_length=False)),
            "/snapshot.cgi": multipart(stream(FRAMES)),  # named like a snapshot, is a stream
            "/still.mjpg": lambda h: h.reply(SNAP),  # named like a stream, is a snapshot
            "/short.mjpg": multipart(stream(FRAMES[:2])),
            "/cut.mjpg": cut,
            "/cutnolength.mjpg": multipart(stream(FRAMES[:1], content_length=False)[:-3000]),
            "/lastnolength.mjpg": multipart(stream(FRAMES[:2], content_length=False)[:-2]),
            "/eoi.mjpg": multipart(THUMBED[0], None),  # ends exactly with the frame's EOI
            "/endless.mjpg": endless,
            "/trickle.mjpg": trickle,
            "/slow.jpg": slow,
            "/flaky.jpg": flaky,
            "/broken.jpg": lambda h: h.reply(b"<h1>oops</h1>", "text/html", status=500),
            "/brokenoff.jpg": broken_off,
            "/garbage.jpg": lambda h: h.reply(GARBAGE),
            "/corrupt.jpg": lambda h: h.reply(SNAP[: len(SNAP) // 2]),
            "/login.html": lambda h: h.reply(LOGIN, "text/html; charset=utf-8"),
            "/empty.jpg": lambda h: h.reply(b""),
        }
    )
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.01})
    thread.start()
    yield srv
    srv.release.set()
    srv.shutdown()
    srv.server_close()
    thread.join()


@pytest.fixture
def quiet_camera_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """No camera credentials from the environment, and short retry back-offs (the camera tests
    use it: ``pytestmark``)."""
    monkeypatch.delenv(camera.USER_ENV, raising=False)
    monkeypatch.delenv(camera.PASSWORD_ENV, raising=False)
    monkeypatch.setattr(_http, "_BACKOFF_S", 0.01)


# -- the Studio (test_web.py, test_web_robot.py): a server per module, with a finished job --


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's Studio data folder (held by ``client``'s server: ``copy_of`` it for another)."""
    return tmp_path_factory.mktemp("studio")


@pytest.fixture(scope="module")
def client(data_dir: Path) -> Iterator[TestClient]:
    """The module's Studio on ``data_dir``, through FastAPI's TestClient."""
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    with TestClient(create_app(data_dir), base_url=LOCAL) as client:
        yield client


@pytest.fixture(scope="module")
def astronaut_bytes(astronaut: np.ndarray) -> bytes:
    return png(astronaut)


@pytest.fixture(scope="module")
def done_job(client: TestClient, astronaut_bytes: bytes) -> dict[str, Any]:
    """One finished job, with the events that showed its progress.

    Its seed is fixed: on about 2 % of random seeds a 1,500-point drawing of this photo keeps
    a scratch the repair could not remove (flagged, as test_store.py's
    test_gallery_flags_a_variant_with_a_scratch checks), and the tests that use it assert none.
    """
    response = upload(client, astronaut_bytes, "astronaut.png", seed="2026")
    assert response.status_code == 201, response.text
    job = response.json()
    assert job["state"] in ("queued", "running") and job["total"] == 2
    events = follow(client, job["id"], probe=True)
    return {"id": job["id"], "events": events, "job": client.get(f"/api/jobs/{job['id']}").json()}


@pytest.fixture(scope="module")
def chosen_job(client: TestClient, done_job: dict[str, Any]) -> str:
    response = client.post(f"/api/jobs/{done_job['id']}/choose", json={"variant": 2})
    assert response.status_code == 200, response.text
    return str(done_job["id"])


# -- the hostile-input cases' inputs: the scripts once per module, the portrait once --


@pytest.fixture(scope="module")
def scripts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A curve, a configuration with short programs, and its pen-down and dry-run scripts."""
    folder = tmp_path_factory.mktemp("hostile")
    cfg = folder / "robot.toml"
    cfg.write_text("[robot]\nmax_moves = 60\n")
    curve = write_curve(folder / "curve.json", wobbly_ring())
    paths = {"dir": folder, "config": cfg, "curve": curve}
    for name, extra in (("real", []), ("dry", ["--dry-run"])):
        script = folder / f"{name}.script"
        main(["plan", str(curve), "-c", str(cfg), "-o", str(script), *extra])
        paths[name] = script
    return paths


@pytest.fixture(scope="session")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """A finished single run (seed 1, with stages.png), and its files (read, never changed:
    a test that writes into such a folder copies it first)."""
    out = tmp_path_factory.mktemp("runs") / "me"
    main(["portrait", *SMALL_PORTRAIT, "-o", str(out), "-s", "1"])
    return out, snapshot(out)


@pytest.fixture(scope="session")
def curve_dir(first_run: tuple[Path, dict[str, bytes]]) -> Path:
    return first_run[0]
