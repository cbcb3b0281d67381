"""web/jobs.py: a job's process and the hints its errors come with; an uploaded name made safe."""

from __future__ import annotations

from pathlib import Path

import pytest


def test_an_uploaded_name_keeps_its_letters_in_any_script() -> None:
    from chitrakar.web.jobs import safe_name

    assert safe_name("पोर्ट्रेट «x».jpg") == "पोर्ट्रेट _x_.jpg"  # vowel signs are marks
    assert safe_name("José Müller.png") == "José Müller.png"
    assert safe_name("C:\\Users\\me\\../../etc/passwd") == "passwd"
    assert safe_name("a\x00b<script>.png") == "a_b_script_.png"  # no controls, no markup
    assert safe_name("\u202eevil.png") == "_evil.png"  # nor a right-to-left override
    assert safe_name("...") == safe_name(None) == "photo"


# hostile inputs (from the hostile passes)


def test_a_missing_mask_rcnn_is_not_the_photos_fault(tmp_path: Path, astronaut_png: Path) -> None:
    import importlib.util
    import multiprocessing

    from chitrakar.web import jobs

    if importlib.util.find_spec("torch") is not None:
        pytest.skip("PyTorch is installed here: the missing-install message cannot be seen")
    folder = tmp_path / "job"
    folder.mkdir()
    (folder / "photo.png").write_bytes(astronaut_png.read_bytes())
    reader, writer = multiprocessing.Pipe(duplex=False)
    params = jobs.JobParams(points=500, variants=1, segmenter="maskrcnn").portrait_params()
    jobs.run_job(str(folder), "photo.png", params, 1, writer)
    messages = []
    while True:
        try:
            messages.append(reader.recv())
        except EOFError:  # run_job closed its end
            break
    kind, text = messages[-1][1], messages[-1][2]
    assert messages[-1][0] == "error" and kind == "MissingDependency"
    assert "pip install" in text
    assert "another photo" not in jobs.HINTS[kind] and "install" in jobs.HINTS[kind]
