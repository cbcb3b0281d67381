"""Stage 2: keep only the person; the background becomes blank.

A segmenter is any callable ``rgb -> probability mask`` registered in :data:`SEGMENTERS`
(a named, swappable choice). The default runs MediaPipe's Selfie Segmentation model, shipped
in ``chitrakar/models`` (Apache-2.0, see ``models/NOTICE``), on the LiteRT interpreter, fully
offline. The post-processing is shared by all segmenters: threshold, keep the largest
connected region (the main sitter), fill holes, and feather the edge inwards so that no
stipple can land in the background.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import ndimage

from ..errors import SegmentationError
from ..params import SEGMENTERS as NAMES
from ..photo.capture import resize_float
from ._advice import KEEP_ALL, SEE_PEOPLE
from ._litert import invoke, load_interpreter

#: A person covering less than this fraction of the image counts as "no person found".
MIN_PERSON_FRACTION = 0.005
#: Parts of the person mask joined to its main body only through a neck narrower than about
#: twice this share of the long side are dropped (:func:`drop_detached`).
BRIDGE_SHARE = 0.01


class Segmenter(Protocol):
    """Maps an (H, W, 3) RGB float image to an (H, W) person probability in [0, 1]."""

    def __call__(self, rgb: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment_person`.

    Attributes
    ----------
    probability : (H, W) float ndarray
        The model's person probability (all ones for ``segmenter="none"``).
    mask : (H, W) bool ndarray
        The chosen person region: one component, holes filled.
    alpha : (H, W) float ndarray
        Feathered mask: 0 outside ``mask``, rising to 1 within ``feather_px`` inside it.
    dropped_px : int
        Pixels of the person region left out as detached (:func:`drop_detached`).
    """

    probability: np.ndarray
    mask: np.ndarray
    alpha: np.ndarray
    dropped_px: int = 0


class MediaPipeSelfieSegmenter:
    """MediaPipe Selfie Segmentation (general model, 256 x 256 RGB input in [0, 1]).

    Parameters
    ----------
    num_threads : int
        Interpreter threads.
    """

    MODEL = "selfie_segmentation.tflite"
    SIZE = 256

    def __init__(self, num_threads: int = 2) -> None:
        self._interpreter = load_interpreter(
            self.MODEL,
            num_threads,
            what="the mediapipe segmenter",
            advice="or use {segmenter} none",
        )
        self._input = self._interpreter.get_input_details()[0]["index"]
        self._output = self._interpreter.get_output_details()[0]["index"]

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        height, width = rgb.shape[:2]
        # the MediaPipe graph stretches the frame to 256 x 256 (no letterbox)
        small = resize_float(rgb, self.SIZE, self.SIZE)
        invoke(self._interpreter, self._input, small.astype(np.float32)[None])
        prob = self._interpreter.get_tensor(self._output)[0, :, :, 0]
        return np.clip(resize_float(prob, width, height), 0.0, 1.0)


def _whole_image(rgb: np.ndarray) -> np.ndarray:
    return np.ones(rgb.shape[:2], np.float64)


def _maskrcnn() -> Segmenter:
    from .maskrcnn import MaskRCNNSegmenter  # PyTorch itself is imported only when it runs

    return MaskRCNNSegmenter()


#: Segmenter factories by name (:data:`chitrakar.params.SEGMENTERS`, in that order).
SEGMENTERS: dict[str, Callable[[], Segmenter]] = dict(
    zip(NAMES, (MediaPipeSelfieSegmenter, _maskrcnn, lambda: _whole_image), strict=True)
)


def get_segmenter(name: str) -> Segmenter:
    """Build the segmenter called ``name`` (see :data:`SEGMENTERS`)."""
    if name not in SEGMENTERS:
        raise SegmentationError(f"unknown segmenter {name!r}; choose from {sorted(SEGMENTERS)}")
    return SEGMENTERS[name]()


@dataclass(frozen=True)
class PersonRegion:
    """One person region of a probability map (numbered left to right from 1)."""

    index: int
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 pixels
    area: float  # fraction of the image
    face: tuple[float, float, float, float] | None  # the largest face box inside, if any
    label: int  # component label in the thresholded map (0: a face outside every region)

    @property
    def has_region(self) -> bool:
        """Whether the segmentation model found this person (else only a face was)."""
        return self.label > 0


def find_people(
    probability: np.ndarray,
    *,
    threshold: float = 0.5,
    faces: Sequence[tuple[float, float, float, float]] = (),
) -> tuple[list[PersonRegion], np.ndarray]:
    """Person regions (connected components large enough to be a person), left to right.

    Each face box (x0, y0, x1, y1) is given to the region that holds its centre.

    Returns
    -------
    people : list of PersonRegion
    labels : (H, W) int ndarray of component labels (0 = background)
    """
    labels, count = ndimage.label(probability > threshold)
    if count == 0:
        return [], labels
    sizes = np.bincount(labels.ravel())[1:]
    found = []
    for label in np.flatnonzero(sizes >= MIN_PERSON_FRACTION * probability.size) + 1:
        rows, cols = np.nonzero(labels == label)
        box = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
        mine = []
        for f in faces:
            cx = min(max(int((f[0] + f[2]) / 2), 0), labels.shape[1] - 1)
            cy = min(max(int((f[1] + f[3]) / 2), 0), labels.shape[0] - 1)
            if labels[cy, cx] == label:
                mine.append(f)
        face = max(mine, key=lambda f: (f[2] - f[0]) * (f[3] - f[1])) if mine else None
        found.append((float(cols.mean()), int(label), box, float(sizes[label - 1]), face))
    found.sort()
    people = [
        PersonRegion(k + 1, box, area / probability.size, face, label)
        for k, (_, label, box, area, face) in enumerate(found)
    ]
    return people, labels


def choose_person(
    people: Sequence[PersonRegion], shape: tuple[int, int], index: int | None
) -> PersonRegion:
    """``index`` (1-based, left to right) if given; else the one with the largest face
    (ties: nearest the centre); else the largest region."""
    if not people:
        raise SegmentationError("no person found in the photo", advice=KEEP_ALL)
    if index is not None:
        if not 1 <= index <= len(people):
            raise SegmentationError(
                f"person {index}: the photo has {len(people)} person(s), numbered 1.."
                f"{len(people)} from the left",
                param="person",
                advice=SEE_PEOPLE,
            )
        return people[index - 1]
    with_face = [p for p in people if p.face is not None]
    if with_face:
        h, w = shape

        def key(p: PersonRegion) -> tuple[float, float]:
            f = p.face
            assert f is not None
            off = np.hypot((f[0] + f[2]) / 2 - w / 2, (f[1] + f[3]) / 2 - h / 2)
            return ((f[2] - f[0]) * (f[3] - f[1]), -off)

        return max(with_face, key=key)
    return max(people, key=lambda p: p.area)


def find_sitters(
    probability: np.ndarray,
    *,
    threshold: float = 0.5,
    faces: Sequence[tuple[float, float, float, float]] = (),
) -> tuple[list[PersonRegion], np.ndarray]:
    """Everyone who could be drawn: the person regions and the faces outside any region.

    Like :func:`find_people`, plus one entry (``label == 0``, ``area == 0``, ``box`` the face
    box) for each face whose centre no region holds: the segmentation model often sees no
    person in a scene (a full-body speaker behind a lectern) where the face detector does.
    Numbered from 1, left to right by the centre of the region or face.
    """
    people, labels = find_people(probability, threshold=threshold, faces=faces)
    h, w = labels.shape
    entries = [((p.box[0] + p.box[2]) / 2, p) for p in people]
    for f in faces:
        cx = min(max(int((f[0] + f[2]) / 2), 0), w - 1)
        cy = min(max(int((f[1] + f[3]) / 2), 0), h - 1)
        if labels[cy, cx] == 0 or all(p.label != labels[cy, cx] for p in people):
            box = (int(f[0]), int(f[1]), int(np.ceil(f[2])), int(np.ceil(f[3])))
            entries.append(((f[0] + f[2]) / 2, PersonRegion(0, box, 0.0, f, 0)))
    entries.sort(key=lambda e: e[0])
    return [dataclasses.replace(p, index=k + 1) for k, (_, p) in enumerate(entries)], labels


def region_mask(
    probability: np.ndarray,
    labels: np.ndarray,
    people: Sequence[PersonRegion],
    chosen: PersonRegion,
    *,
    threshold: float = 0.5,
    keep_threshold: float = 0.25,
) -> np.ndarray:
    """The chosen person's region, grown into unsure pixels connected to it, holes filled.

    ``people`` and ``labels`` come from :func:`find_people` (or :func:`find_sitters`) on
    ``probability``; where the model is unsure (hair, a raised hand) the pixel is kept rather
    than cut, but never one nearer another person.
    """
    core = labels == chosen.label
    grown, _ = ndimage.label(probability > min(keep_threshold, threshold))
    keep = np.unique(grown[core])
    mask = np.isin(grown, keep[keep > 0]) | core
    regions = [p.label for p in people if p.label > 0]
    if len(regions) > 1:
        # unsure pixels can bridge two people: keep only those nearer the chosen one
        others = np.isin(labels, regions)
        _, (iy, ix) = ndimage.distance_transform_edt(~others, return_indices=True)
        mask &= labels[iy, ix] == chosen.label
    return np.asarray(ndimage.binary_fill_holes(mask), bool)


def feather(mask: np.ndarray, feather_px: float) -> np.ndarray:
    """Alpha of a mask: 0 outside, rising to 1 within ``feather_px`` inside its edge."""
    if feather_px > 0:
        return np.clip(ndimage.distance_transform_edt(mask) / feather_px, 0.0, 1.0)
    return mask.astype(np.float64)


def person_mask(
    probability: np.ndarray,
    *,
    threshold: float = 0.5,
    feather_px: float = 4.0,
    faces: Sequence[tuple[float, float, float, float]] = (),
    person: int | None = None,
    keep_threshold: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """Clean a person probability map into one filled region and a feathered alpha.

    The region is the chosen person (:func:`choose_person`), grown into every pixel above
    ``keep_threshold`` connected to it (:func:`region_mask`). Holes are filled and the edge
    feathered inwards.

    Returns
    -------
    mask : (H, W) bool ndarray
    alpha : (H, W) float ndarray

    Raises
    ------
    SegmentationError
        If no region covers at least :data:`MIN_PERSON_FRACTION` of the image, or ``person``
        is not one of the people found.
    """
    people, labels = find_people(probability, threshold=threshold, faces=faces)
    if not people:
        raise no_person_error(labels)
    chosen = choose_person(people, probability.shape, person)
    mask = region_mask(
        probability, labels, people, chosen, threshold=threshold, keep_threshold=keep_threshold
    )
    return mask, feather(mask, feather_px)


def no_person_error(labels: np.ndarray) -> SegmentationError:
    """The error for a map without a person region (saying how large its largest region is)."""
    largest = labels.max()
    share = 0.0 if largest == 0 else np.bincount(labels.ravel())[1:].max() / labels.size
    return SegmentationError(
        f"no person found in the photo (largest region covers {share:.1%})", advice=KEEP_ALL
    )


def segment_person(
    rgb: np.ndarray,
    *,
    segmenter: str | Segmenter = "mediapipe",
    threshold: float = 0.5,
    feather_px: float = 4.0,
    faces: Sequence[tuple[float, float, float, float]] = (),
    person: int | None = None,
) -> Segmentation:
    """Find the person in ``rgb``.

    Parameters
    ----------
    rgb : (H, W, 3) float ndarray in [0, 1]
    segmenter : str or Segmenter
        A name from :data:`SEGMENTERS` or a ready segmenter.
    threshold : float
        Probability above which a pixel belongs to the person.
    feather_px : float
        Width of the inward edge ramp of ``alpha``.
    faces : sequence of face boxes, optional
        Picks the person holding the largest face (see :func:`choose_person`).
    person : int, optional
        Picks person K (1-based, left to right) instead.

    Returns
    -------
    Segmentation
    """
    model = get_segmenter(segmenter) if isinstance(segmenter, str) else segmenter
    probability = model(rgb)
    if segmenter == "none" or model is _whole_image:
        mask = np.ones(rgb.shape[:2], bool)
        return Segmentation(probability, mask, mask.astype(np.float64))
    mask, alpha = person_mask(
        probability, threshold=threshold, feather_px=feather_px, faces=faces, person=person
    )
    kept, dropped = drop_detached(mask)
    if dropped:
        # stipples there would be joined to the body by strokes across the paper
        mask, alpha = kept, np.where(kept, alpha, 0.0)
    return Segmentation(probability, mask, alpha, dropped)


def drop_detached(mask: np.ndarray, *, bridge_px: float | None = None) -> tuple[np.ndarray, int]:
    """The main body of a person mask, without the parts that hang on by a thread.

    A region is opened (eroded, then dilated) by a disc of radius ``bridge_px``: whatever is
    narrower than the disc (a strand of hair, a thin bridge of unsure pixels, a separate
    speck) disappears, and the largest piece left is the main body. The other pieces are
    blobs joined to the body by something thinner than the disc, or not at all: they are
    dropped, with the thin parts that touch them (the bridges). Thin parts that touch only
    the body (hair, fingers) stay. A tour reaches stipples on such a blob along straight
    edges over the background.

    Parameters
    ----------
    mask : (H, W) bool ndarray
    bridge_px : float, optional
        Radius of the disc; by default :data:`BRIDGE_SHARE` of the long side (at least 1).

    Returns
    -------
    mask : (H, W) bool ndarray
        The kept region (``mask`` itself when nothing is dropped).
    dropped : int
        Pixels dropped.
    """
    radius = max(1.0, BRIDGE_SHARE * max(mask.shape)) if bridge_px is None else bridge_px
    r = int(np.floor(radius))
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = xx * xx + yy * yy <= radius * radius
    opened = ndimage.binary_opening(mask, structure=disc)
    blobs, count = ndimage.label(opened)
    if count <= 1:
        return mask, 0
    body = blobs == np.argmax(np.bincount(blobs.ravel())[1:]) + 1
    others = opened & ~body
    # the thin parts (what the opening took away) beyond the body's rounded-off fringe, and
    # those of them that touch another blob: the bridges to it; thin parts that touch only
    # the body (hair, fingers) stay
    fringe = ndimage.binary_dilation(body, structure=disc)
    thin, _ = ndimage.label(mask & ~opened & ~fringe, structure=np.ones((3, 3), bool))
    near = ndimage.binary_dilation(others, structure=np.ones((3, 3), bool))
    bridges = np.unique(thin[near])
    kept = mask & ~others & ~np.isin(thin, bridges[bridges > 0])
    dropped = int(np.count_nonzero(mask) - np.count_nonzero(kept))
    return (kept, dropped) if dropped else (mask, 0)
