"""Human demonstrations: leasing images, two-point labels, skips, undo, progress, review."""
