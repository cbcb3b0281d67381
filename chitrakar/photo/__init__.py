"""Stage 1, capture: photos from files, bytes, IP cameras and webcams.

Pixels in, nothing about people.
"""
