"""web/app.py: what the Studio's routes serve."""

from __future__ import annotations

from pathlib import Path

from _harness import finished_job, job_doc, make_variant_folder, write_job
from PIL import Image

# hostile inputs (from the hostile passes)


def test_linked_variant_files_are_not_served(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    job = write_job(tmp_path, 1, job_doc(f"{1:032x}", state="done", error=None))
    folder = tmp_path / "jobs" / job
    make_variant_folder(folder, ["variant-01/curve.svg"])
    (folder / "variant-01" / "curve.svg").symlink_to("/etc/hostname")
    (folder / "variant-01" / "curve.json").unlink()
    (folder / "variant-01" / "curve.json").symlink_to("/etc/hostname")
    with TestClient(create_app(tmp_path), base_url="http://127.0.0.1") as client:
        assert client.get(f"/api/jobs/{job}").status_code == 200
        for route in ("curve.svg", "download/json", "plan"):
            response = client.get(f"/api/jobs/{job}/variants/1/{route}")
            assert response.status_code == 404, (route, response.text)


def test_no_file_is_served_through_a_link_out_of_its_job(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    secret = tmp_path / "secret.jpg"
    Image.new("RGB", (40, 40), "red").save(secret)  # any file of the machine: a JPEG here
    job = finished_job(tmp_path, 1)
    folder = tmp_path / "jobs" / job
    (folder / "framed.jpg").symlink_to(secret)
    (folder / "contact-sheet.png").symlink_to(secret)
    # a whole job folder that is a link to another job's (elsewhere, with its photo)
    elsewhere = finished_job(tmp_path / "other", 2)
    linked = tmp_path / "jobs" / f"{2:032x}"
    linked.symlink_to(tmp_path / "other" / "jobs" / elsewhere)
    with TestClient(create_app(tmp_path), base_url="http://127.0.0.1") as client:
        framed = client.get(f"/api/jobs/{job}/framed.jpg")
        assert framed.status_code == 200 and framed.content != secret.read_bytes()
        assert (folder / "framed.jpg").is_file() and not (folder / "framed.jpg").is_symlink()
        assert client.get(f"/api/jobs/{job}/contact-sheet.png").status_code == 404
        for route in ("", "/photo", "/framed.jpg", "/variants/1/curve.svg"):
            assert client.get(f"/api/jobs/{linked.name}{route}").status_code == 404, route
    assert secret.read_bytes()[:2] == b"\xff\xd8"  # never written through the link
