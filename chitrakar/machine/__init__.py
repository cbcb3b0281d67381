"""Stage 8 on paper: placement, motion planning, reachability, URScript, plotter files and
drawing jobs.
"""
