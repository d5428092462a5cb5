"""The paper's Example 1, as data: the cube ``meshes/example1_cube.obj`` (side 4, centred at the origin).

Four fingers on the faces x = +2, y = +2, z = +2, y = -2 (faces 0, 1, 2, 3 of the shipped OBJ), mu 0.1,
8 cone edges; Approach 1 starts from the paper's random points, Approach 2 from eq. (14).  The method's
settings are the preset ``paper`` (:data:`formclosure_ros.common.options.PRESETS`).
"""

#: Mesh of Example 1, relative to the package's share directory (and to the repository).
MESH = "meshes/example1_cube.obj"
#: One face per finger.
FACES = (0, 1, 2, 3)
#: The paper's random initial grasp (Approach 1), one point per face.
RANDOM_START = ((2.0, 1.9, -1.8), (-1.9, 2.0, -1.8), (1.5, 1.8, 2.0), (1.9, -2.0, 1.9))
