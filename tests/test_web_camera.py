"""The Studio's camera (routes/camera.py): "Take photo" from a snapshot camera on 127.0.0.1."""

from __future__ import annotations

import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import LOCAL, png
from fastapi.testclient import TestClient

from chitrakar.web import create_app


class _Snapshot(BaseHTTPRequestHandler):
    frame = b""

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        self.send_header("Content-Length", str(len(self.frame)))
        self.end_headers()
        self.wfile.write(self.frame)

    def log_message(self, format: str, *args: Any) -> None:
        pass


@pytest.mark.slow
def test_take_photo_from_the_camera(tmp_path: Path, astronaut: np.ndarray) -> None:
    _Snapshot.frame = png(astronaut[::4, ::4])
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Snapshot)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://user:pw@127.0.0.1:{server.server_port}/snap.png"
        with TestClient(create_app(tmp_path, camera=url), base_url=LOCAL) as client:
            info = client.get("/api/info").json()
            assert info["camera"] == f"http://127.0.0.1:{server.server_port}/snap.png"  # no pw
            frame = client.post("/api/camera/capture")
            assert frame.status_code == 200 and frame.headers["content-type"] == "image/png"
            assert frame.content == _Snapshot.frame
    finally:
        server.shutdown()
        server.server_close()
        thread.join()
