"""photo/camera.py: the camera named (parsed, redacted), the photo made of a frame, frames saved,
RTSP and webcams through OpenCV (a fake ``cv2``). Its HTTP client is tested in test_http.py."""

from __future__ import annotations

import io
import os
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import fails
from fake_camera import ASTRONAUT, PASSWORD, SMALL, SNAP, SNAP_PNG, USER, CameraServer, encode
from PIL import Image

from chitrakar.errors import CameraError, InputImageError, ParameterError
from chitrakar.photo import camera
from chitrakar.photo.camera import CameraSource

pytestmark = pytest.mark.usefixtures("quiet_camera_environment")


# --- parsing ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "kind", "url", "index"),
    [
        (
            "http://192.168.1.20:88/cgi-bin/CGIProxy.fcgi?cmd=snapPicture2",
            "http",
            "http://192.168.1.20:88/cgi-bin/CGIProxy.fcgi?cmd=snapPicture2",
            None,
        ),
        ("https://admin:x@cam.local/video.mjpg", "mjpeg", "https://cam.local/video.mjpg", None),
        ("HTTP://cam/axis-cgi/mjpg/video.cgi", "mjpeg", "http://cam/axis-cgi/mjpg/video.cgi", None),
        ("rtsp://u:p@10.0.0.5:554/videoMain", "rtsp", "rtsp://10.0.0.5:554/videoMain", None),
        ("0", "device", "", 0),
        (" 1 ", "device", "", 1),
    ],
)
def test_parse_camera(spec: str, kind: str, url: str, index: int | None) -> None:
    assert camera.parse_camera(spec) == CameraSource(kind, url, index)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("", "no camera given"),
        ("ftp://cam/snap.jpg", "unknown camera"),
        ("camera.jpg", "unknown camera"),
        ("http://", "has no host"),
        ("http://cam:port/", "malformed"),
        (f"http://admin:{PASSWORD[:4]}/{PASSWORD[4:]}@cam/", "percent-encoded"),
    ],
)
def test_parse_camera_rejects(spec: str, words: str) -> None:
    with pytest.raises(CameraError, match=words) as info:
        camera.parse_camera(spec)
    assert PASSWORD[4:] not in str(info.value)


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("http://u:pw@cam:88/a?cmd=x&usr=admin&pwd=secret", "http://***@cam:88/a?cmd=x&usr=***&pwd=***"),
        ("http://admin:p@ss@cam/", "http://***@cam/"),
        ("http://cam/cgi-bin/CGIProxy.fcgi&usr=admin&pwd=1&cmd=X", "http://cam/cgi-bin/CGIProxy.fcgi&usr=***&pwd=***&cmd=X"),
        ("http://cam/videostream.cgi?user=a&PWD=b", "http://cam/videostream.cgi?user=***&PWD=***"),
        ("rtsp://cam:554/live?pwd=", "rtsp://cam:554/live?pwd=***"),
        ("http://cam/snap.jpg", "http://cam/snap.jpg"),
    ],
)  # fmt: skip
def test_redact(url: str, shown: str) -> None:
    assert camera.redact(url) == shown


def test_source_repr_hides_query_secrets() -> None:
    source = camera.parse_camera(f"http://{USER}:{PASSWORD}@cam/x?usr={USER}&pwd={PASSWORD}")
    assert PASSWORD in source.url  # Foscam's query is kept as written: it is needed to fetch
    for text in (repr(source), str(source), source.label):
        assert PASSWORD not in text and "usr=***" in text


# --- snapshots: the photo made of a frame -----------------------------------------------------


def test_snapshot_and_photo(server: CameraServer) -> None:
    assert camera.grab_frame(server.url("/snap.jpg")) == SNAP
    photo = camera.capture_photo(server.url("/snap.jpg"))
    assert photo.rgb.shape == (512, 512, 3) and photo.rgb.dtype == np.float64
    assert np.abs(photo.rgb - ASTRONAUT / 255.0).mean() < 0.03
    assert photo.source == server.url("/snap.jpg")
    assert photo.source_size == (512, 512)
    assert camera.capture_photo(server.url("/snap.jpg"), max_size=200).rgb.shape == (200, 200, 3)
    assert camera.grab_frame(server.url("/snap.png")) == SNAP_PNG


def test_tiny_frame_is_an_input_error(server: CameraServer) -> None:
    with pytest.raises(InputImageError, match="at least 32 px"):
        camera.capture_photo(server.url("/tiny.jpg"))


# --- arguments --------------------------------------------------------------------------------


def test_bad_arguments() -> None:
    with pytest.raises(ParameterError, match="timeout"):
        camera.grab_frame("http://cam/snap.jpg", timeout=0)
    with pytest.raises(ParameterError, match="retries"):
        camera.grab_frame("http://cam/snap.jpg", retries=-1)


# --- saving -----------------------------------------------------------------------------------


def test_save_frame(server: CameraServer, tmp_path: Path) -> None:
    out = camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame.jpg")
    assert out == tmp_path / "frame.jpg" and out.read_bytes() == SNAP  # as it came
    png = camera.save_frame(server.url("/snap.jpg"), tmp_path / "sub" / "frame.PNG")
    assert png.read_bytes().startswith(b"\x89PNG")
    with Image.open(png) as image:
        assert image.size == (512, 512)
    jpg = camera.save_frame(server.url("/snap.png"), tmp_path / "from-png.jpeg")
    assert jpg.read_bytes().startswith(b"\xff\xd8\xff")
    with pytest.raises(ParameterError, match=r"unknown image suffix '\.txt'"):
        camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame.txt")
    with pytest.raises(ParameterError, match="unknown image suffix ''"):
        camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame")
    assert server.hits["/snap.jpg"] == 2  # a bad suffix is refused before the camera is asked


def test_save_frame_failure_keeps_the_old_file(
    server: CameraServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "frame.jpg"
    path.write_bytes(b"old frame")
    with pytest.raises(CameraError, match="broken JPEG"):
        camera.save_frame(server.url("/corrupt.jpg"), path)
    assert path.read_bytes() == b"old frame" and os.listdir(tmp_path) == ["frame.jpg"]

    def refuse(src: str, dst: str) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(camera.ChitrakarError, match="cannot write the frame"):
        camera.save_frame(server.url("/snap.jpg"), path)
    assert path.read_bytes() == b"old frame" and os.listdir(tmp_path) == ["frame.jpg"]


# --- OpenCV: RTSP and webcams -----------------------------------------------------------------


@pytest.mark.parametrize("spec", ["rtsp://cam.local:554/videoMain", "0"])
def test_opencv_missing(monkeypatch: pytest.MonkeyPatch, spec: str) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # import cv2 now raises ImportError
    with pytest.raises(CameraError) as info:
        camera.grab_frame(spec)
    assert str(info.value) == (
        "RTSP/webcam capture needs OpenCV: pip install 'chitrakar[camera]' (opencv-python-headless)"
    )


class FakeVideoCapture:
    """Stands in for cv2.VideoCapture (OpenCV is not a test dependency)."""

    opened = True
    made: list[FakeVideoCapture] = []  # noqa: RUF012

    def __init__(self, *args: Any) -> None:
        self.args = args
        self.grabs = 0
        self.released = False
        FakeVideoCapture.made.append(self)

    def isOpened(self) -> bool:  # OpenCV's name
        return self.opened

    def grab(self) -> bool:
        self.grabs += 1
        return True

    def read(self) -> tuple[bool, np.ndarray]:
        return True, np.ascontiguousarray(SMALL.astype(np.uint8)[..., ::-1])  # BGR

    def release(self) -> None:
        self.released = True


@pytest.fixture
def fake_cv2(monkeypatch: pytest.MonkeyPatch) -> type[FakeVideoCapture]:
    module = types.ModuleType("cv2")
    module.VideoCapture = FakeVideoCapture  # type: ignore[attr-defined]
    module.CAP_FFMPEG = 1900  # type: ignore[attr-defined]
    module.CAP_PROP_OPEN_TIMEOUT_MSEC = 53  # type: ignore[attr-defined]
    module.CAP_PROP_READ_TIMEOUT_MSEC = 54  # type: ignore[attr-defined]
    module.IMWRITE_JPEG_QUALITY = 1  # type: ignore[attr-defined]
    module.error = type("error", (Exception,), {})  # type: ignore[attr-defined]
    module.imencode = lambda ext, bgr, params: (  # type: ignore[attr-defined]
        True,
        np.frombuffer(encode(bgr[..., ::-1]), np.uint8),
    )
    monkeypatch.setitem(sys.modules, "cv2", module)
    FakeVideoCapture.made = []
    monkeypatch.setattr(FakeVideoCapture, "opened", True)
    return FakeVideoCapture


def test_rtsp_through_opencv(
    fake_cv2: type[FakeVideoCapture], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(camera.USER_ENV, USER)
    monkeypatch.setenv(camera.PASSWORD_ENV, "p@ss word")
    frame = camera.grab_frame("rtsp://cam.local:554/videoMain", timeout=0.5, warmup_frames=3)
    (video,) = fake_cv2.made
    assert video.args == (
        "rtsp://robot:p%40ss%20word@cam.local:554/videoMain",
        1900,
        [53, 500, 54, 500],
    )
    assert video.grabs == 3 and video.released
    with Image.open(io.BytesIO(frame)) as image:
        assert image.format == "JPEG" and image.size == SMALL.shape[1::-1]

    photo = camera.capture_photo("0")
    assert fake_cv2.made[-1].args == (0,)  # no timeout parameters for a local device
    assert photo.source == "device 0" and photo.rgb.shape == (*SMALL.shape[:2], 3)


def test_opencv_cannot_open(
    fake_cv2: type[FakeVideoCapture], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fake_cv2, "opened", False)
    error = fails(f"rtsp://{USER}:{PASSWORD}@cam.local/live", retries=1)
    assert str(error) == (
        "cannot open camera rtsp://cam.local/live (OpenCV gives no reason) (after 2 attempts)"
    )
    assert len(fake_cv2.made) == 2 and all(v.released for v in fake_cv2.made)


# hostile inputs (from the hostile passes)


def test_camera_url_port_out_of_range() -> None:
    from chitrakar.errors import CameraError
    from chitrakar.photo.camera import grab_frame

    for url in ("http://127.0.0.1:70000/snap.jpg", "http://127.0.0.1:0/snap.jpg"):
        with pytest.raises(CameraError, match="port") as info:
            grab_frame(url)
        assert info.value.exit_code == 2
