"""The object: mesh loading, the surface's clean-up and union, planar faces and their polygons."""
