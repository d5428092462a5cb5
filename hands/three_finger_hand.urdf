<?xml version="1.0"?>
<!-- A three-finger test hand: fingers at 120 degrees, phalanges 5, 4 and 3 cm of radius 7 mm, fingertip balls of 9 mm. Written by tools/make_test_hands.py. -->
<robot name="three_finger_hand">
  <link name="palm">
    <visual><geometry><box size="0.09 0.09 0.02"/></geometry></visual>
    <collision><geometry><box size="0.09 0.09 0.02"/></geometry></collision>
  </link>
  <joint name="finger0_joint0" type="revolute">
    <parent link="palm"/>
    <child link="finger0_link0"/>
    <origin xyz="0.035 0 0.01" rpy="0 0 0.000000"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.35" upper="1.4" effort="5" velocity="3"/>
  </joint>
  <link name="finger0_link0">
    <visual><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></collision>
  </link>
  <joint name="finger0_joint1" type="revolute">
    <parent link="finger0_link0"/>
    <child link="finger0_link1"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger0_link1">
    <visual><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></collision>
  </link>
  <joint name="finger0_joint2" type="revolute">
    <parent link="finger0_link1"/>
    <child link="finger0_link2"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger0_link2">
    <visual><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></collision>
  </link>
  <joint name="finger0_tip_joint" type="fixed">
    <parent link="finger0_link2"/>
    <child link="finger0_tip"/>
    <origin xyz="0 0 0.03"/>
  </joint>
  <link name="finger0_tip">
    <collision><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
  <joint name="finger1_joint0" type="revolute">
    <parent link="palm"/>
    <child link="finger1_link0"/>
    <origin xyz="-0.0175 0.0303109 0.01" rpy="0 0 2.094395"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.35" upper="1.4" effort="5" velocity="3"/>
  </joint>
  <link name="finger1_link0">
    <visual><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></collision>
  </link>
  <joint name="finger1_joint1" type="revolute">
    <parent link="finger1_link0"/>
    <child link="finger1_link1"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger1_link1">
    <visual><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></collision>
  </link>
  <joint name="finger1_joint2" type="revolute">
    <parent link="finger1_link1"/>
    <child link="finger1_link2"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger1_link2">
    <visual><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></collision>
  </link>
  <joint name="finger1_tip_joint" type="fixed">
    <parent link="finger1_link2"/>
    <child link="finger1_tip"/>
    <origin xyz="0 0 0.03"/>
  </joint>
  <link name="finger1_tip">
    <collision><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
  <joint name="finger2_joint0" type="revolute">
    <parent link="palm"/>
    <child link="finger2_link0"/>
    <origin xyz="-0.0175 -0.0303109 0.01" rpy="0 0 4.188790"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.35" upper="1.4" effort="5" velocity="3"/>
  </joint>
  <link name="finger2_link0">
    <visual><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.007" length="0.05"/></geometry></collision>
  </link>
  <joint name="finger2_joint1" type="revolute">
    <parent link="finger2_link0"/>
    <child link="finger2_link1"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger2_link1">
    <visual><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.007" length="0.04"/></geometry></collision>
  </link>
  <joint name="finger2_joint2" type="revolute">
    <parent link="finger2_link1"/>
    <child link="finger2_link2"/>
    <origin xyz="0 0 0.04" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger2_link2">
    <visual><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></visual>
    <collision><origin xyz="0 0 0.015"/><geometry><cylinder radius="0.007" length="0.03"/></geometry></collision>
  </link>
  <joint name="finger2_tip_joint" type="fixed">
    <parent link="finger2_link2"/>
    <child link="finger2_tip"/>
    <origin xyz="0 0 0.03"/>
  </joint>
  <link name="finger2_tip">
    <collision><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
</robot>
