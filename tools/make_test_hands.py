"""Write the test hands of hands/: URDFs of primitive geometry, so that tests need no third-party file.

    python tools/make_test_hands.py

* ``three_finger_hand.urdf``: a palm of 9 x 9 x 2 cm; three fingers at 120 degrees on a circle of radius
  3.5 cm around the palm's z axis, phalanges of 5, 4 and 3 cm;
* ``four_finger_hand.urdf``: a palm of 9 x 10 x 2 cm; three fingers side by side at x = +3.5 cm
  (y = -3, 0, +3 cm), phalanges of 5, 3.5 and 2.5 cm, and an opposable thumb at x = -3.5 cm facing
  them, phalanges of 4.5, 3.5 and 3 cm.

Every finger has three revolute joints flexing toward the palm's axis (positive angles close the hand)
and ends in a link ``<finger>_tip`` whose origin is the end of the last phalanx; every phalanx is a
cylinder of radius 7 mm and the fingertip a sphere of 9 mm. The root link is ``palm``; the fingers rise
along its +z.
"""

from __future__ import annotations

import math
from pathlib import Path

HANDS = Path(__file__).resolve().parents[1] / "hands"
RADIUS = 0.009
#: Radius of the phalanges: thinner than the fingertip ball, so that the ball touches at any angle of the
#: last phalanx up to 90 degrees to the surface without the phalanx touching too.
PHALANX = 0.007
#: Limits of the first joint and of the others (radians).
LIMITS = ((-0.35, 1.4), (0.0, 1.6))


def _finger(name: str, xyz, yaw: float, lengths) -> str:
    parts, parent = [], "palm"
    for k, length in enumerate(lengths):
        link, (lower, upper) = f"{name}_link{k}", LIMITS[min(k, 1)]
        origin = (f'xyz="{xyz[0]:g} {xyz[1]:g} {xyz[2]:g}" rpy="0 0 {yaw:.6f}"' if k == 0
                  else f'xyz="0 0 {lengths[k - 1]:g}" rpy="0 0 0"')
        cylinder = (f'<origin xyz="0 0 {length / 2:g}"/>'
                    f'<geometry><cylinder radius="{PHALANX:g}" length="{length:g}"/>')
        parts.append(f"""  <joint name="{name}_joint{k}" type="revolute">
    <parent link="{parent}"/>
    <child link="{link}"/>
    <origin {origin}/>
    <axis xyz="0 -1 0"/>
    <limit lower="{lower:g}" upper="{upper:g}" effort="5" velocity="3"/>
  </joint>
  <link name="{link}">
    <visual>{cylinder}</geometry></visual>
    <collision>{cylinder}</geometry></collision>
  </link>""")
        parent = link
    parts.append(f"""  <joint name="{name}_tip_joint" type="fixed">
    <parent link="{parent}"/>
    <child link="{name}_tip"/>
    <origin xyz="0 0 {lengths[-1]:g}"/>
  </joint>
  <link name="{name}_tip">
    <collision><geometry><sphere radius="{RADIUS:g}"/></geometry></collision>
  </link>""")
    return "\n".join(parts)


def _hand(name: str, palm, fingers, doc: str) -> str:
    box = f'<geometry><box size="{palm[0]:g} {palm[1]:g} {palm[2]:g}"/></geometry>'
    body = "\n".join(_finger(*f) for f in fingers)
    return f"""<?xml version="1.0"?>
<!-- {doc} Written by tools/make_test_hands.py. -->
<robot name="{name}">
  <link name="palm">
    <visual>{box}</visual>
    <collision>{box}</collision>
  </link>
{body}
</robot>
"""


def main() -> None:
    HANDS.mkdir(exist_ok=True)
    three = [(f"finger{i}", (0.035 * math.cos(a), 0.035 * math.sin(a), 0.01), a, (0.05, 0.04, 0.03))
             for i, a in enumerate((0.0, 2 * math.pi / 3, 4 * math.pi / 3))]
    (HANDS / "three_finger_hand.urdf").write_text(_hand(
        "three_finger_hand", (0.09, 0.09, 0.02), three,
        "A three-finger test hand: fingers at 120 degrees, phalanges 5, 4 and 3 cm of radius 7 mm, "
        "fingertip balls of 9 mm."))
    four = [(f"finger{i}", (0.035, y, 0.01), 0.0, (0.05, 0.035, 0.025))
            for i, y in enumerate((-0.03, 0.0, 0.03))]
    four.append(("thumb", (-0.035, 0.0, 0.01), math.pi, (0.045, 0.035, 0.03)))
    (HANDS / "four_finger_hand.urdf").write_text(_hand(
        "four_finger_hand", (0.09, 0.10, 0.02), four,
        "A four-finger test hand: three fingers side by side and an opposable thumb, phalanges of radius "
        "7 mm, fingertip balls of 9 mm."))


if __name__ == "__main__":
    main()
