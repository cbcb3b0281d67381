"""The Studio's camera (routes/camera.py): "Take photo" from a snapshot camera on 127.0.0.1."""

from __future__ import annotations

import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import LOCAL, png, upload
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
            # every camera job was "camera.jpg": the frame is named by when it was taken, and
            # a job made from it is named by that time
            named = re.fullmatch(
                r'inline; filename="(camera-(\d{4}-\d\d-\d\d)-(\d\d)(\d\d)(\d\d)\.png)"',
                frame.headers["content-disposition"],
            )
            assert named is not None, frame.headers["content-disposition"]
            job = upload(client, frame.content, named[1]).json()
            client.post(f"/api/jobs/{job['id']}/cancel", json={})
            assert job["name"] == f"camera {named[2]} {named[3]}:{named[4]}:{named[5]}"
            assert job["photo_name"] == named[1]
    finally:
        server.shutdown()
        server.server_close()
        thread.join()
