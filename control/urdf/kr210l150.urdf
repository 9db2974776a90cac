<?xml version="1.0"?>
<!--
  KUKA KR 210 L150, kinematic elements only, written for vservo from the numbers of
  control/src/kr210.rs (docs/robots.md, KR 210 section 3). Those numbers are the evaluated
  ROS-Industrial model kuka_kr210_support/urdf/kr210l150_macro.xacro of
  ros-industrial/kuka_experimental (melodic-devel at e78bbd15, macro last changed in 652600df,
  with the flange link). The xacro writes radians(deg); the values below are those products
  printed to round-trip (e.g. radians(185) = 3.2288591161895095), upper of joint_a3 is
  radians(155 - 90). No visual, collision or inertial elements.
  Joint zeros and signs are the URDF's, not the KUKA controller's (docs/robots.md, KR 210 note 3).
-->
<robot name="kuka_kr210">
  <link name="base_link"/>
  <link name="link_1"/>
  <link name="link_2"/>
  <link name="link_3"/>
  <link name="link_4"/>
  <link name="link_5"/>
  <link name="link_6"/>
  <link name="flange"/>
  <link name="tool0"/>

  <joint name="joint_a1" type="revolute">
    <origin xyz="-0.00262 0.00097586 0.33099" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <!-- radians(-185) .. radians(185), radians(123) -->
    <limit lower="-3.2288591161895095" upper="3.2288591161895095" effort="0" velocity="2.1467549799530254"/>
  </joint>
  <joint name="joint_a2" type="revolute">
    <origin xyz="0.35277 -0.037476 0.4192" rpy="0 0 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 1 0"/>
    <!-- radians(-45) .. radians(85), radians(115) -->
    <limit lower="-0.7853981633974483" upper="1.4835298641951802" effort="0" velocity="2.007128639793479"/>
  </joint>
  <joint name="joint_a3" type="revolute">
    <origin xyz="-9.8483e-05 -0.1475 1.2499" rpy="0 0 0"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 1 0"/>
    <!-- radians(-210) .. radians(155 - 90), radians(112) -->
    <limit lower="-3.6651914291880923" upper="1.1344640137963142" effort="0" velocity="1.9547687622336491"/>
  </joint>
  <joint name="joint_a4" type="revolute">
    <origin xyz="0.95795 0.184 -0.055059" rpy="0 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="1 0 0"/>
    <!-- radians(-350) .. radians(350), radians(179) -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="3.12413936106985"/>
  </joint>
  <joint name="joint_a5" type="revolute">
    <origin xyz="0.542 0 0" rpy="0 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 1 0"/>
    <!-- radians(-125) .. radians(125), radians(172) -->
    <limit lower="-2.181661564992912" upper="2.181661564992912" effort="0" velocity="3.001966313430247"/>
  </joint>
  <joint name="joint_a6" type="revolute">
    <origin xyz="0.1925 0 0" rpy="0 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="1 0 0"/>
    <!-- radians(-350) .. radians(350), radians(219) -->
    <limit lower="-6.1086523819801535" upper="6.1086523819801535" effort="0" velocity="3.822271061867582"/>
  </joint>
  <joint name="joint_a6-flange" type="fixed">
    <origin xyz="0.0375 0 -0.00023924" rpy="0 0 0"/>
    <parent link="link_6"/>
    <child link="flange"/>
  </joint>
  <!-- tool0: the flange turned +90 degrees about y (z out of the mounting face), docs/robots.md KR 210 section 4 -->
  <joint name="flange-tool0" type="fixed">
    <origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
    <parent link="flange"/>
    <child link="tool0"/>
  </joint>
</robot>
