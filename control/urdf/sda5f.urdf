<?xml version="1.0"?>
<!--
  Yaskawa MOTOMAN SDA5F (torso and two 7-axis arms), kinematic elements only, written for vservo
  from the numbers of control/src/sda5f.rs (docs/robots.md, SDA5F sections 2-4). Those numbers are
  the evaluated ROS-Industrial model motoman_sda5f_support (urdf/sda5f_macro.xacro, identical to the
  checked-in urdf/sda5f.urdf) of ros-industrial/motoman at 084492a4, reachable only from the
  unmerged pull request #71. No visual, collision or inertial elements.
  * pi/2 is the generated URDF's printed 1.5707963268 and pi its 3.14159265359; the two literals
    3.14 (yaw of joint_3_e, pitch of tool0) are kept (docs/robots.md, SDA5F note 4).
  * The right arm is the macro with reflect = -1: y of joint 1 negated, shoulder rpy (pi/2, pi, 0),
    axes of joints 1, 3, 5 and 7 negated; the same limits.
  * torso_joint_b2 mimics torso_joint_b1 on a duplicate body with no children (no degree of
    freedom; its mimic element is ignored by vservo's parser).
  * The zero-angle convention has not been checked against a real controller (SDA5F note 9).
-->
<robot name="motoman_sda5f">
  <link name="base_link"/>
  <link name="torso_link_b1"/>
  <link name="torso_link_b2"/>
  <link name="arm_left_link_1_s"/>
  <link name="arm_left_link_2_l"/>
  <link name="arm_left_link_3_e"/>
  <link name="arm_left_link_4_u"/>
  <link name="arm_left_link_5_r"/>
  <link name="arm_left_link_6_b"/>
  <link name="arm_left_link_7_t"/>
  <link name="arm_left_link_tool0"/>
  <link name="arm_right_link_1_s"/>
  <link name="arm_right_link_2_l"/>
  <link name="arm_right_link_3_e"/>
  <link name="arm_right_link_4_u"/>
  <link name="arm_right_link_5_r"/>
  <link name="arm_right_link_6_b"/>
  <link name="arm_right_link_7_t"/>
  <link name="arm_right_link_tool0"/>

  <joint name="torso_joint_b1" type="revolute">
    <origin xyz="0.045 0 0.7296" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="torso_link_b1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.957" upper="2.957" effort="0" velocity="3.14"/>
  </joint>
  <joint name="torso_joint_b2" type="revolute">
    <origin xyz="0.045 0 0.7296" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="torso_link_b2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.957" upper="2.957" effort="0" velocity="3.14"/>
    <mimic joint="torso_joint_b1" multiplier="1" offset="0"/>
  </joint>

  <!-- left arm (reflect = +1) -->
  <joint name="arm_left_joint_1_s" type="revolute">
    <origin xyz="0.150 0.101 0.1704" rpy="-1.5707963268 0 0"/>
    <parent link="torso_link_b1"/>
    <child link="arm_left_link_1_s"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="4.71" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_left_joint_2_l" type="revolute">
    <origin xyz="0.0195 0 0.142" rpy="-1.5707963268 0 -1.5707963268"/>
    <parent link="arm_left_link_1_s"/>
    <child link="arm_left_link_2_l"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.90" upper="1.90" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_left_joint_3_e" type="revolute">
    <origin xyz="0 -0.165 -0.0195" rpy="-1.5707963268 0 3.14"/>
    <parent link="arm_left_link_2_l"/>
    <child link="arm_left_link_3_e"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.95" upper="2.95" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_left_joint_4_u" type="revolute">
    <origin xyz="-0.085 0.017 0.105" rpy="-1.5707963268 0 0"/>
    <parent link="arm_left_link_3_e"/>
    <child link="arm_left_link_4_u"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="2.00" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_left_joint_5_r" type="revolute">
    <origin xyz="-0.134 -0.060 -0.017" rpy="-1.5707963268 0 -1.5707963268"/>
    <parent link="arm_left_link_4_u"/>
    <child link="arm_left_link_5_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.13" upper="3.13" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_left_joint_6_b" type="revolute">
    <origin xyz="0 0.015 -0.136" rpy="0 1.5707963268 -1.5707963268"/>
    <parent link="arm_left_link_5_r"/>
    <child link="arm_left_link_6_b"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.90" upper="1.90" effort="0" velocity="4.00"/>
  </joint>
  <joint name="arm_left_joint_7_t" type="revolute">
    <origin xyz="0.148 0 0.015" rpy="-1.5707963268 0 1.5707963268"/>
    <parent link="arm_left_link_6_b"/>
    <child link="arm_left_link_7_t"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.13" upper="3.13" effort="0" velocity="6.10"/>
  </joint>
  <joint name="arm_left_joint_tool0" type="fixed">
    <origin xyz="0 0 -0.05" rpy="0 3.14 0"/>
    <parent link="arm_left_link_7_t"/>
    <child link="arm_left_link_tool0"/>
  </joint>

  <!-- right arm (reflect = -1) -->
  <joint name="arm_right_joint_1_s" type="revolute">
    <origin xyz="0.150 -0.101 0.1704" rpy="1.5707963268 3.14159265359 0"/>
    <parent link="torso_link_b1"/>
    <child link="arm_right_link_1_s"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1.57" upper="4.71" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_right_joint_2_l" type="revolute">
    <origin xyz="0.0195 0 0.142" rpy="-1.5707963268 0 -1.5707963268"/>
    <parent link="arm_right_link_1_s"/>
    <child link="arm_right_link_2_l"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.90" upper="1.90" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_right_joint_3_e" type="revolute">
    <origin xyz="0 -0.165 -0.0195" rpy="-1.5707963268 0 3.14"/>
    <parent link="arm_right_link_2_l"/>
    <child link="arm_right_link_3_e"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.95" upper="2.95" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_right_joint_4_u" type="revolute">
    <origin xyz="-0.085 0.017 0.105" rpy="-1.5707963268 0 0"/>
    <parent link="arm_right_link_3_e"/>
    <child link="arm_right_link_4_u"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="2.00" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_right_joint_5_r" type="revolute">
    <origin xyz="-0.134 -0.060 -0.017" rpy="-1.5707963268 0 -1.5707963268"/>
    <parent link="arm_right_link_4_u"/>
    <child link="arm_right_link_5_r"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.13" upper="3.13" effort="0" velocity="3.48"/>
  </joint>
  <joint name="arm_right_joint_6_b" type="revolute">
    <origin xyz="0 0.015 -0.136" rpy="0 1.5707963268 -1.5707963268"/>
    <parent link="arm_right_link_5_r"/>
    <child link="arm_right_link_6_b"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.90" upper="1.90" effort="0" velocity="4.00"/>
  </joint>
  <joint name="arm_right_joint_7_t" type="revolute">
    <origin xyz="0.148 0 0.015" rpy="-1.5707963268 0 1.5707963268"/>
    <parent link="arm_right_link_6_b"/>
    <child link="arm_right_link_7_t"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-3.13" upper="3.13" effort="0" velocity="6.10"/>
  </joint>
  <joint name="arm_right_joint_tool0" type="fixed">
    <origin xyz="0 0 -0.05" rpy="0 3.14 0"/>
    <parent link="arm_right_link_7_t"/>
    <child link="arm_right_link_tool0"/>
  </joint>
</robot>
