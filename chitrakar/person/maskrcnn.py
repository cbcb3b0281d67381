"""Mask R-CNN person segmentation (the paper's segmenter), on torchvision; PyTorch is optional.

The paper segments the sitter with Mask R-CNN. This module runs torchvision's
``maskrcnn_resnet50_fpn`` (ResNet-50-FPN, COCO's 91 labels, person = label 1) as a
:class:`~chitrakar.person.segment.Segmenter`: :class:`MaskRCNNSegmenter` finds every person
instance, chooses one (the person whose mask holds the largest face, or person K from the left),
and returns that person's soft probability map for the shared post-processing in
:func:`chitrakar.person.segment.person_mask`.

PyTorch and torchvision are imported only when a model is loaded or run, so importing this module
costs nothing and works without them (``pip install 'chitrakar[maskrcnn]'`` adds them). The COCO
weights are never downloaded behind the user's back: they are read from a ``--weights FILE``, or
from torchvision's own cache (``$TORCH_HOME/hub/checkpoints``) where
``maskrcnn_resnet50_fpn(weights="DEFAULT")`` leaves them; ``download=True`` lets torchvision
fetch them when they are not cached.

The pure parts, :func:`postprocess`, :func:`select_person` and :func:`keep_hair`, take NumPy
arrays (or anything with ``.numpy()``), so they are tested without PyTorch.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

import numpy as np
from scipy import ndimage

from ..errors import MissingDependencyError, ParameterError, SegmentationError
from ..photo.capture import as_rgb, resize_float
from ._advice import KEEP_ALL, SEE_PEOPLE

# for annotations only: torch is optional (imported when a model is loaded), and Face is only
# named in annotations here
if TYPE_CHECKING:
    import torch

    from .face import Face

#: COCO's label of a person in torchvision's detection models (0 is the background).
PERSON_LABEL = 1

#: Labels of the COCO detection models (background + 90 category ids, some unused).
COCO_NUM_CLASSES = 91

#: Default of :attr:`MaskRCNNSegmenter.keep_threshold`: instance-mask probability above which an
#: unsure pixel connected to the person is kept (hair, a raised hand), see :func:`keep_hair`.
KEEP_THRESHOLD = 0.35

#: A face belongs to the person whose mask covers the centre of its box with at least this mean
#: probability (the best such person, when masks overlap).
FACE_HOLD = 0.5

NEEDS_TORCH = "the maskrcnn segmenter needs PyTorch: pip install 'chitrakar[maskrcnn]'"

#: One line for the user, formatted with the ``path`` looked in.
WEIGHTS_NOT_FOUND = (
    "Mask R-CNN weights not found (looked for {path}): run `python -c 'import torchvision; "
    'torchvision.models.detection.maskrcnn_resnet50_fpn(weights="DEFAULT")\'` '
    "on a machine with internet and copy the file it saves in ~/.cache/torch/hub/checkpoints "
    "to that path"
)
#: ... and the advice that goes with it.
WEIGHTS_ADVICE = "or give the file with {weights} FILE"


class MaskRCNNUnavailable(MissingDependencyError, SegmentationError):
    """PyTorch or the COCO weights are not installed: not the photo's fault."""


NO_PERSON = "no person found in the photo by Mask R-CNN"

#: The state-dict entry whose first dimension is the number of labels the model predicts.
_CLASS_KEY = "roi_heads.box_predictor.cls_score.weight"


def _torch() -> tuple[Any, Any]:
    """``(torch, torchvision)``, imported on first use."""
    try:
        import torch
        import torchvision
    except ImportError:
        raise MaskRCNNUnavailable(NEEDS_TORCH) from None
    except OSError as exc:  # a wheel whose shared libraries do not load on this machine
        raise MaskRCNNUnavailable(f"PyTorch could not be loaded ({exc}); {NEEDS_TORCH}") from None
    return torch, torchvision


@dataclass(frozen=True, eq=False)  # eq=False: comparing the mask arrays with == is ambiguous
class PersonInstance:
    """One person instance found by Mask R-CNN.

    Attributes
    ----------
    mask : (H, W) float ndarray in [0, 1]
        The instance's soft mask (the model's per-pixel person probability), at the image's size.
    box : (float, float, float, float)
        ``(x0, y0, x1, y1)`` image pixels.
    score : float
        The detector's confidence in [0, 1].
    """

    mask: np.ndarray
    box: tuple[float, float, float, float]
    score: float

    @property
    def area(self) -> float:
        """Expected number of pixels of the person: the sum of :attr:`mask`."""
        return float(self.mask.sum())

    @property
    def center_x(self) -> float:
        """x of the mask's centroid (probability-weighted), or of the box if the mask is empty."""
        total = self.mask.sum()
        if total <= 0:
            return (self.box[0] + self.box[2]) / 2.0
        columns = self.mask.sum(axis=0)
        # pixel (row r, column c) covers [c, c + 1): its centre is at c + 0.5
        return float((columns * (np.arange(columns.size) + 0.5)).sum() / total)


def _array(value: Any) -> np.ndarray:
    """An array, or a (CPU or GPU) torch tensor, as a NumPy array."""
    if hasattr(value, "detach"):  # a torch tensor: leave autograd and the device first
        value = value.detach().cpu().numpy()
    return np.asarray(value)


def postprocess(
    output: Mapping[str, Any],
    image_shape: tuple[int, ...],
    *,
    score_threshold: float = 0.5,
    label: int = PERSON_LABEL,
) -> list[PersonInstance]:
    """The person instances of one torchvision detection result, at the image's size.

    Parameters
    ----------
    output : mapping
        What a torchvision Mask R-CNN returns for one image: ``boxes`` (N, 4) ``x0, y0, x1, y1``,
        ``labels`` (N,), ``scores`` (N,) and ``masks`` (N, 1, h, w) or (N, h, w) probabilities in
        [0, 1] (or 0/255 integers), all in the pixels of the image the model was given. NumPy
        arrays or torch tensors.
    image_shape : tuple
        ``(H, W, ...)`` of the photo; when the model saw a smaller copy (``h, w`` differ), the
        masks are resized to ``(H, W)`` and the boxes scaled with them.
    score_threshold : float
        Instances scoring less are dropped.
    label : int
        The label kept (COCO's person, 1).

    Returns
    -------
    list of PersonInstance
        Sorted left to right by the x of their mask's centroid. Instances whose mask nowhere
        reaches 0.5 are left out: no person region can be made of them.
    """
    height, width = int(image_shape[0]), int(image_shape[1])
    labels = _array(output["labels"]).reshape(-1)
    scores = _array(output["scores"]).reshape(-1).astype(np.float64)
    boxes = _array(output["boxes"]).reshape(-1, 4).astype(np.float64)
    masks = _array(output["masks"])
    if masks.ndim == 4:  # torchvision's (N, 1, h, w)
        masks = masks[:, 0]
    if masks.ndim != 3 or not len(labels) == len(scores) == len(boxes) == len(masks):
        raise ValueError(
            "expected N boxes, labels, scores and (N, [1,] h, w) masks, got "
            f"{boxes.shape}, {labels.shape}, {scores.shape}, {_array(output['masks']).shape}"
        )
    mask_h, mask_w = masks.shape[1:]
    sx, sy = width / mask_w, height / mask_h
    people = []
    for i in np.flatnonzero((labels == label) & (scores >= score_threshold)):
        mask = masks[i].astype(np.float64)
        if not np.issubdtype(masks.dtype, np.floating) and mask.max() > 1:
            mask /= 255.0  # an 8-bit mask
        if (mask_h, mask_w) != (height, width):
            mask = resize_float(mask, width, height)
        if not mask.max() >= 0.5:
            continue  # nowhere sure: no region can come of it (a degenerate box, say)
        x0, y0, x1, y1 = boxes[i]
        people.append(
            PersonInstance(
                np.clip(mask, 0.0, 1.0), (x0 * sx, y0 * sy, x1 * sx, y1 * sy), float(scores[i])
            )
        )
    return sorted(people, key=lambda p: p.center_x)


def _box(face: Face | Sequence[float]) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (face.box if hasattr(face, "box") else face)[:4]
    return float(x0), float(y0), float(x1), float(y1)


def _holding(mask: np.ndarray, box: tuple[float, float, float, float]) -> float:
    """Mean of ``mask`` over the central half of a face box (0 when that is off the image).

    The centre, not the whole box: a face box's corners show hair or background, and a
    neighbour's shoulder may reach into them.
    """
    x0, y0, x1, y1 = box
    cx, cy, qw, qh = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 4, (y1 - y0) / 4
    height, width = mask.shape
    c0, c1 = max(int(np.floor(cx - qw)), 0), min(int(np.ceil(cx + qw)), width)
    r0, r1 = max(int(np.floor(cy - qh)), 0), min(int(np.ceil(cy + qh)), height)
    if c1 <= c0 or r1 <= r0:
        return 0.0
    return float(mask[r0:r1, c0:c1].mean())


def select_person(
    people: Sequence[PersonInstance],
    faces: Sequence[Face | Sequence[float]],
    image_shape: tuple[int, ...],
    *,
    index: int | None = None,
) -> int:
    """Which of ``people`` to draw.

    Parameters
    ----------
    people : sequence of PersonInstance
        Left to right, as :func:`postprocess` returns them.
    faces : sequence of Face or (x0, y0, x1, y1)
        Faces in the photo (:func:`chitrakar.person.face.detect_faces`), or their boxes.
    image_shape : tuple
        ``(H, W, ...)`` of the photo.
    index : int, optional
        Person K, counted from 1 on the left; overrides the default choice.

    Returns
    -------
    int
        0-based position in ``people``. By default the person whose mask holds the largest face
        (ties: the face nearest the image centre), the choice the other segmenters make;
        a face belongs to the person whose mask covers the centre of its box best, if that cover
        is at least :data:`FACE_HOLD`. If no person holds a face, the largest person (ties: the
        most central).

    Raises
    ------
    SegmentationError
        If ``people`` is empty, or ``index`` is not one of them.
    """
    if not people:
        raise SegmentationError(NO_PERSON, advice=KEEP_ALL)
    count = len(people)
    if index is not None:
        if not 1 <= index <= count:
            raise SegmentationError(
                f"person {index}: the photo has {count} person(s), numbered 1..{count} "
                "from the left",
                param="person",
                advice=SEE_PEOPLE,
            )
        return index - 1
    height, width = int(image_shape[0]), int(image_shape[1])

    def offset(x: float, y: float) -> float:
        return float(np.hypot(x - width / 2, y - height / 2))

    best: tuple[tuple[float, float], int] | None = None
    for face in faces:
        box = _box(face)
        cover = [_holding(p.mask, box) for p in people]
        holder = int(np.argmax(cover))
        if cover[holder] < FACE_HOLD:
            continue  # a face on a poster, or of someone Mask R-CNN missed
        key = (
            (box[2] - box[0]) * (box[3] - box[1]),
            -offset((box[0] + box[2]) / 2, (box[1] + box[3]) / 2),
        )
        if best is None or key > best[0]:
            best = (key, holder)
    if best is not None:
        return best[1]
    keys = [(p.area, -offset(p.center_x, (p.box[1] + p.box[3]) / 2)) for p in people]
    return max(range(count), key=lambda i: keys[i])


def keep_hair(probability: np.ndarray, keep_threshold: float | None = KEEP_THRESHOLD) -> np.ndarray:
    """Remap an instance mask so that a 0.5 threshold also keeps unsure pixels on the person.

    Mask R-CNN's 28 x 28 instance masks are least sure at hair and other fine, low-contrast
    edges, where they fall below 0.5 while still well above the background's. A pixel with
    probability above ``keep_threshold`` that is connected (8-neighbourhood) to the confident
    part (>= 0.5) is kept: the map is stretched piecewise linearly, ``keep_threshold -> 0.5`` and
    ``1 -> 1``, so it stays soft and monotone and the shared 0.5 threshold of
    :func:`chitrakar.person.segment.person_mask` cuts it at ``keep_threshold``. Unsure pixels not
    connected to the person stay below 0.5.

    Parameters
    ----------
    probability : (H, W) float ndarray in [0, 1]
    keep_threshold : float or None
        None (or >= 0.5) returns ``probability`` unchanged.

    Returns
    -------
    (H, W) float ndarray in [0, 1]
    """
    prob = np.clip(np.asarray(probability, np.float64), 0.0, 1.0)
    if keep_threshold is None or keep_threshold >= 0.5:
        return prob
    if keep_threshold <= 0:
        raise ParameterError(f"keep_threshold must be in (0, 0.5), got {keep_threshold}")
    unsure, _ = ndimage.label(prob > keep_threshold, structure=np.ones((3, 3), bool))
    anchors = np.unique(unsure[prob >= 0.5])
    attached = np.isin(unsure, anchors[anchors > 0])
    lower = 0.5 * prob / keep_threshold
    upper = 0.5 + 0.5 * (prob - keep_threshold) / (1.0 - keep_threshold)
    below_half = np.nextafter(0.5, 0.0)
    return np.where(attached, upper, np.minimum(lower, below_half))


def cached_weights_path() -> Path:
    """Where torchvision caches the COCO Mask R-CNN weights (the file may not exist).

    ``torch.hub.get_dir()/checkpoints/<file name of the weights' URL>``: ``$TORCH_HOME/hub``,
    by default ``~/.cache/torch/hub``.
    """
    torch, torchvision = _torch()
    url = torchvision.models.detection.MaskRCNN_ResNet50_FPN_Weights.DEFAULT.url
    return Path(torch.hub.get_dir()) / "checkpoints" / Path(urlparse(url).path).name


def _read_state_dict(path: Path) -> dict[str, Any]:
    import pickle

    torch, _ = _torch()
    try:
        # weights_only: a .pth is a pickle, and only tensors are read out of it, never code
        loaded = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, OSError, EOFError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SegmentationError(f"could not read {path} as PyTorch weights ({first})") from None
    # training scripts (torchvision's references among them) wrap the state dict
    for key in ("model", "state_dict"):
        if isinstance(loaded, Mapping) and isinstance(loaded.get(key), Mapping):
            loaded = loaded[key]
    if not isinstance(loaded, Mapping) or not all(isinstance(k, str) for k in loaded):
        raise SegmentationError(f"{path} holds no state dict (a mapping of names to tensors)")
    return dict(loaded)


def load_model(
    weights: str | Path | None = None, *, device: str = "cpu", download: bool = False
) -> torch.nn.Module:
    """torchvision's ``maskrcnn_resnet50_fpn`` with trained weights, in eval mode.

    Parameters
    ----------
    weights : str or Path, optional
        A ``.pth`` state dict (as ``torch.save(model.state_dict(), FILE)`` writes it; a training
        checkpoint with the state dict under ``"model"`` or ``"state_dict"`` works too). A model
        fine-tuned with fewer labels loads as well, as long as label 1 is the person. Default:
        torchvision's COCO weights from its cache (:func:`cached_weights_path`).
    device : str
        ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
    download : bool
        When the COCO weights are not cached, let torchvision download them (170 MB) instead of
        failing.

    Returns
    -------
    torch.nn.Module

    Raises
    ------
    SegmentationError
        PyTorch missing, weights missing, unreadable or of another model, device unusable.
    """
    torch, torchvision = _torch()
    if weights is not None:
        path = Path(weights)
        if not path.is_file():
            raise MaskRCNNUnavailable(f"Mask R-CNN weights file not found: {path}")
        state = _read_state_dict(path)
        source = str(path)
    else:
        path = cached_weights_path()
        source = f"the cached COCO weights {path}"
        # look in the cache first: torchvision would otherwise try the network, which fails
        # slowly (or hangs) offline
        if path.is_file():
            state = _read_state_dict(path)
        elif not download:
            raise MaskRCNNUnavailable(
                WEIGHTS_NOT_FOUND.format(path=path), param="weights", advice=WEIGHTS_ADVICE
            )
        else:
            url = torchvision.models.detection.MaskRCNN_ResNet50_FPN_Weights.DEFAULT.url
            try:
                state = torch.hub.load_state_dict_from_url(
                    url, map_location="cpu", progress=False, check_hash=True, weights_only=True
                )
            except (OSError, RuntimeError, ValueError) as exc:  # URLError is an OSError
                raise MaskRCNNUnavailable(
                    f"{WEIGHTS_NOT_FOUND.format(path=path)} (download failed: {exc})",
                    param="weights",
                    advice=WEIGHTS_ADVICE,
                ) from None
    head = state.get(_CLASS_KEY)
    num_classes = int(head.shape[0]) if head is not None else COCO_NUM_CLASSES
    # weights_backbone=None too: the default would fetch ImageNet weights that the state dict
    # replaces anyway. (Its BatchNorm layers then are not frozen, which changes nothing in eval
    # mode, and both variants' state dicts load into it.)
    model = torchvision.models.detection.maskrcnn_resnet50_fpn(
        weights=None, weights_backbone=None, num_classes=num_classes
    )
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        detail = str(exc).strip().splitlines()
        raise SegmentationError(
            f"{source} is not a Mask R-CNN ResNet-50-FPN state dict "
            f"({detail[1].strip() if len(detail) > 1 else detail[0]})"
        ) from None
    return _to_device(model, device)


def _to_device(model: Any, device: str) -> Any:
    try:
        return model.to(device).eval()
    except (RuntimeError, AssertionError, ValueError) as exc:  # unknown or unavailable device
        raise SegmentationError(f"cannot run Mask R-CNN on device {device!r} ({exc})") from None


class MaskRCNNSegmenter:
    """Mask R-CNN (torchvision, COCO) as a segmenter: the chosen person's probability map.

    Parameters
    ----------
    weights : str or Path, optional
        A ``.pth`` state dict; default torchvision's cached COCO weights (see :func:`load_model`).
    device : str
        Torch device to run on.
    score_threshold : float
        Person instances the detector is less sure of are ignored.
    max_size : int
        The model sees the photo with its long side at this many pixels (shrunk, or enlarged
        by the model's own resize); the masks come back at the photo's size. Smaller is faster
        and coarser (the times: docs/decisions.md).
    person_index : int, optional
        Always take person K, counted from 1 on the left (see :func:`select_person`).
    keep_threshold : float or None
        Unsure pixels above this instance-mask probability and connected to the person are
        kept (:func:`keep_hair`); None returns the instance mask as it is.
    face_detector : callable, optional
        ``rgb -> faces`` used to choose among several people; default
        :func:`chitrakar.person.face.detect_faces`.
    download : bool
        Let torchvision download the COCO weights when they are not cached.
    model : torch.nn.Module, optional
        A ready torchvision Mask R-CNN to use instead of loading ``weights``
        (:meth:`from_model`).

    Attributes
    ----------
    model : torch.nn.Module
    last_people : list of PersonInstance
        Every person instance of the last call, left to right.
    last_choice : int or None
        Position in :attr:`last_people` of the person the last call returned.

    Notes
    -----
    The segmenter sets the model's resolution (``model.transform``) and its internal score
    threshold (``model.roi_heads.score_thresh``) to match its own parameters.
    """

    def __init__(
        self,
        weights: str | Path | None = None,
        *,
        device: str = "cpu",
        score_threshold: float = 0.5,
        max_size: int = 800,
        person_index: int | None = None,
        keep_threshold: float | None = KEEP_THRESHOLD,
        face_detector: Callable[[np.ndarray], Sequence[Face]] | None = None,
        download: bool = False,
        model: Any = None,
    ) -> None:
        # the cheap checks first: a bad option should not cost a model load
        self._configure(device, score_threshold, max_size, person_index, keep_threshold)
        self.face_detector = face_detector
        self._attach(
            load_model(weights, device=device, download=download) if model is None else model
        )

    @classmethod
    def from_model(cls, model: Any, **options: Any) -> MaskRCNNSegmenter:
        """A segmenter around a ready torchvision Mask R-CNN (moved to ``device``, eval mode);
        ``options`` are the constructor's (``device=``, ``max_size=``, ...)."""
        return cls(model=model, **options)

    def _configure(
        self,
        device: str,
        score_threshold: float,
        max_size: int,
        person_index: int | None,
        keep_threshold: float | None,
    ) -> None:
        if not 0.0 <= score_threshold <= 1.0:
            raise ParameterError(f"score_threshold must be in [0, 1], got {score_threshold}")
        if max_size < 32:
            raise ParameterError(f"max_size must be at least 32 px, got {max_size}")
        if person_index is not None and person_index < 1:
            raise ParameterError(f"person counts from 1, got {person_index}", param="person")
        if keep_threshold is not None and not 0.0 < keep_threshold <= 1.0:
            raise ParameterError(f"keep_threshold must be in (0, 1], got {keep_threshold}")
        self.device = device
        self.score_threshold = float(score_threshold)
        self.max_size = int(max_size)
        self.person_index = person_index
        self.keep_threshold = keep_threshold
        self.last_people: list[PersonInstance] = []
        self.last_choice: int | None = None

    def _attach(self, model: Any) -> None:
        self.model = _to_device(model, self.device)
        transform = getattr(self.model, "transform", None)
        if transform is not None:
            # the long side is what we bound; torchvision's default (short side 800, long side
            # up to 1333) would enlarge a 1000 x 750 photo to 1067 x 800
            transform.min_size = (self.max_size,)
            transform.max_size = self.max_size
        heads = getattr(self.model, "roi_heads", None)
        if heads is not None:
            # its own threshold (0.05) would have masks pasted for up to 100 instances that
            # postprocess then drops
            heads.score_thresh = self.score_threshold

    def _raw(self, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """The model's person detections on ``rgb`` shrunk to ``max_size``, as NumPy arrays."""
        torch, _ = _torch()
        height, width = rgb.shape[:2]
        scale = self.max_size / max(height, width)
        if scale < 1.0:
            # shrinking here (antialiased) rather than in the model: the masks are then pasted
            # at the small size, and only the people's are enlarged
            size = (max(1, round(width * scale)), max(1, round(height * scale)))
            rgb = np.clip(resize_float(rgb, *size), 0.0, 1.0)
        tensor = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1), np.float32))
        with torch.inference_mode():
            out = self.model([tensor.to(self.device)])[0]
            # keep what postprocess keeps before copying to NumPy: up to 100 full-size masks
            keep = (out["labels"] == PERSON_LABEL) & (out["scores"] >= self.score_threshold)
            return {k: _array(out[k][keep]) for k in ("boxes", "labels", "scores", "masks")}

    def people(self, rgb: np.ndarray) -> list[PersonInstance]:
        """Every person instance in ``rgb`` (H, W, 3) float in [0, 1], left to right."""
        image = as_rgb(rgb)
        return postprocess(self._raw(image), image.shape, score_threshold=self.score_threshold)

    def choose(self, rgb: np.ndarray, people: Sequence[PersonInstance]) -> np.ndarray:
        """The map :meth:`__call__` returns, for ``people`` already found in ``rgb``."""
        faces: Sequence[Face | Sequence[float]] = []
        if self.person_index is None and len(people) > 1:
            faces = self._faces(as_rgb(rgb))
        index = select_person(people, faces, rgb.shape, index=self.person_index)
        self.last_people, self.last_choice = list(people), index
        return keep_hair(people[index].mask, self.keep_threshold)

    def _faces(self, rgb: np.ndarray) -> Sequence[Face]:
        if self.face_detector is not None:
            return self.face_detector(rgb)
        from .face import detect_faces

        try:
            return detect_faces(rgb)
        except SegmentationError:
            # the face models could not run (no LiteRT on this platform): faces only settle
            # which of several people to draw, and the largest one is a sound choice without
            return []

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """The chosen person's probability map, (H, W) float in [0, 1].

        Raises
        ------
        SegmentationError
            If no person scores at least :attr:`score_threshold`, or :attr:`person_index` is
            not one of the people found.
        """
        return self.choose(rgb, self.people(rgb))
