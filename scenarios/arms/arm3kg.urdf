<?xml version="1.0"?>
<!-- A 3 kg / 1.5 kg arm of two 0.4 m links (issue 18): link 1 a uniform rod, link 2 with
     its centre of mass 0.15 m from the elbow; motors in drake:rotor_inertia (1e-5 kg m^2
     behind 100:1 and 80:1 gears, J = 0.1 and 0.064 kg m^2); a tip frame. -->
<robot name="arm3kg" xmlns:drake="http://drake.mit.edu">
  <link name="world"/>
  <link name="base"/>
  <joint name="weld" type="fixed"><parent link="world"/><child link="base"/></joint>
  <link name="link1">
    <inertial><origin xyz="0.2 0 0"/><mass value="3.0"/>
      <inertia ixx="0.004" iyy="0.04" izz="0.04" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.4"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.15 0 0"/><mass value="1.5"/>
      <inertia ixx="0.001" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.2 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.02" length="0.4"/></geometry></visual>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="continuous"><parent link="base"/><child link="link1"/>
    <axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
  <joint name="joint2" type="continuous"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.4 0 0"/><axis xyz="0 1 0"/><dynamics damping="0.01"/></joint>
  <joint name="tip_weld" type="fixed"><parent link="link2"/><child link="tip"/>
    <origin xyz="0.4 0 0"/></joint>
  <transmission type="SimpleTransmission" name="t1">
    <actuator name="motor1"><drake:rotor_inertia value="1e-05"/>
      <drake:gear_ratio value="100"/></actuator>
    <joint name="joint1"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="t2">
    <actuator name="motor2"><drake:rotor_inertia value="1e-05"/>
      <drake:gear_ratio value="80"/></actuator>
    <joint name="joint2"/><mechanicalReduction>1</mechanicalReduction></transmission>
</robot>
