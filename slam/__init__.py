"""slamscope's SLAM library: sources, front-end, association, iSAM2 back-end, metrics.

No UI code lives here; ``app/`` imports this package, never the other way round.
"""
