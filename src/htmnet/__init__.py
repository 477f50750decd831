"""HTMNet: depth completion for transparent and reflective objects."""
