"""web/app.py: what the Studio's routes serve."""

from __future__ import annotations

from pathlib import Path

from _harness import job_doc, make_variant_folder, write_job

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
