"""What a run writes and shows: the portrait record, pictures, scores, curve.json and the
staged output folders.
"""
