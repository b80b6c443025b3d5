<?xml version="1.0"?>
<!-- A 0.5 kg desktop arm: 0.3 kg and 0.2 kg uniform rods of 0.15 m and 0.12 m, 1e-7 kg m^2
     rotors behind 100:1 gears (J = 1e-3 kg m^2, in drake:rotor_inertia), a tip frame. -->
<robot name="desktop" xmlns:drake="http://drake.mit.edu">
  <link name="world"/>
  <link name="base"/>
  <joint name="weld" type="fixed"><parent link="world"/><child link="base"/></joint>
  <link name="link1">
    <inertial><origin xyz="0.075 0 0"/><mass value="0.3"/>
      <inertia ixx="5e-5" iyy="5.625e-4" izz="5.625e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.06 0 0"/><mass value="0.2"/>
      <inertia ixx="2e-5" iyy="2.4e-4" izz="2.4e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="continuous"><parent link="base"/><child link="link1"/>
    <axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
  <joint name="elbow" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.15 0 0"/><axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
  <joint name="tip_weld" type="fixed"><parent link="link2"/><child link="tip"/>
    <origin xyz="0.12 0 0"/></joint>
  <transmission type="SimpleTransmission" name="t1">
    <actuator name="m1"><drake:rotor_inertia value="1e-7"/>
      <drake:gear_ratio value="100"/></actuator>
    <joint name="shoulder"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="t2">
    <actuator name="m2"><drake:rotor_inertia value="1e-7"/>
      <drake:gear_ratio value="100"/></actuator>
    <joint name="elbow"/><mechanicalReduction>1</mechanicalReduction></transmission>
</robot>
