"""Vision core (paper §3.2.1, §3.3.1): segmentation, coverage, candidates, rasterised maps."""
