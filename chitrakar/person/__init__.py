"""Stage 2, the person: segmentation (MediaPipe, Mask R-CNN), faces (BlazeFace, FaceMesh) and
the face-aware importance map.
"""
