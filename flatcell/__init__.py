"""flatcell: dual-arm fabric flattening after Ma et al., Machines 2025 (13), 923."""

__version__ = "0.1.0"
