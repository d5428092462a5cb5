"""Grasp catalogues: one object's grasps as rows, the Parquet database, the Dask runner over many meshes."""
