"""The scene around the object and the fingertip's body: obstacles, supports, admissible contacts."""
