<?xml version="1.0"?>
<!--
  boom7: a second reconfigurable arm, unlike reconf6. SI units,
  radians. Seven motors and four passive lockable joints in three lock groups (docs/PHYSICS.md
  section 6):

    motors (theta order)  base_yaw, shoulder_pitch, elbow_pitch, wrist_pitch, wrist_yaw,
                          wrist_roll, tool_pitch
    lock group "boom1"    ext1           a slide along boom 1 (no twist)
    lock group "boom2"    roll2, ext2    a cylinder: a twist about and a slide along boom 2
    lock group "knuckle"  knuckle        a revolute joint between the wrist's pitch and yaw

  Joint order (depth first): base_yaw, shoulder_pitch, ext1, elbow_pitch, roll2, ext2,
  wrist_pitch, knuckle, wrist_yaw, wrist_roll, tool_pitch; the docking frame is "tool".
  ext1 and ext2 are the distances between the two motors a boom carries (their origins are put
  back at the proximal motor). Each boom is an outer tube on its proximal body and an inner tube
  on its distal body. With the defaults the tubes overlap and stay between the boom's two motors
  over the slides' whole range [ext_min, ext_max] = [0.9, 1.45] m: the inner tube spans
  [ext - inner_length, ext] = [0.15, 0.9] .. [0.7, 1.45] m from the proximal motor, the outer
  one [r_drum, outer_length] = [0.063, 0.8] m (0.1 m of overlap at full extension).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="boom7">

  <xacro:arg name="mount_height" default="0.25"/>  <!-- base_yaw -> shoulder_pitch along z -->
  <xacro:arg name="outer_length" default="0.8"/>   <!-- outer tube of each boom -->
  <xacro:arg name="inner_length" default="0.75"/>  <!-- inner tube of each boom -->
  <xacro:arg name="ext_min" default="0.9"/>        <!-- lower limit of ext1, ext2 [m] -->
  <xacro:arg name="ext_max" default="1.45"/>       <!-- upper limit of ext1, ext2 [m] -->
  <xacro:arg name="wrist_step" default="0.15"/>    <!-- between the wrist's joints [m] -->
  <xacro:arg name="tube_radius" default="0.035"/>
  <xacro:arg name="tube_density" default="1.2"/>   <!-- [kg/m] -->
  <xacro:arg name="joint_mass" default="1.5"/>     <!-- each joint body [kg] -->
  <xacro:arg name="joint_inertia" default="0.002"/><!-- isotropic [kg m^2] -->
  <xacro:arg name="knuckle_limit" default="1.5"/>  <!-- |knuckle| [rad] -->
  <xacro:arg name="shoulder_effort" default="60.0"/>  <!-- base_yaw .. elbow_pitch [N m] -->
  <xacro:arg name="wrist_effort" default="25.0"/>     <!-- the wrist's and the tool's [N m] -->
  <xacro:arg name="platform_size" default="1.0"/>  <!-- the platform box's side [m] -->

  <xacro:property name="r_tube" value="$(arg tube_radius)"/>
  <xacro:property name="rho" value="$(arg tube_density)"/>
  <xacro:property name="m_joint" value="$(arg joint_mass)"/>
  <xacro:property name="i_joint" value="$(arg joint_inertia)"/>
  <xacro:property name="outer" value="$(arg outer_length)"/>
  <xacro:property name="inner" value="$(arg inner_length)"/>
  <xacro:property name="step" value="$(arg wrist_step)"/>
  <xacro:property name="r_drum" value="${1.8 * r_tube}"/>
  <xacro:property name="l_drum" value="${2.5 * r_tube}"/>
  <xacro:property name="side" value="$(arg platform_size)"/>

  <material name="steel"><color rgba="0.60 0.62 0.66 1"/></material>
  <material name="teal"><color rgba="0.10 0.60 0.60 1"/></material>
  <material name="red"><color rgba="0.80 0.25 0.20 1"/></material>
  <material name="sand"><color rgba="0.85 0.78 0.55 1"/></material>

  <xacro:property name="rpy_x" value="0 ${pi / 2} 0"/>
  <xacro:property name="rpy_y" value="${pi / 2} 0 0"/>
  <xacro:property name="rpy_z" value="0 0 0"/>

  <xacro:macro name="shape" params="xyz rpy radius length material">
    <visual>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
      <material name="${material}"/>
    </visual>
    <collision>
      <origin xyz="${xyz}" rpy="${rpy}"/>
      <geometry><cylinder radius="${radius}" length="${length}"/></geometry>
    </collision>
  </xacro:macro>

  <xacro:macro name="body" params="name rpy material">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <mass value="${m_joint}"/>
        <inertia ixx="${i_joint}" iyy="${i_joint}" izz="${i_joint}" ixy="0" ixz="0" iyz="0"/>
      </inertial>
      <xacro:shape xyz="0 0 0" rpy="${rpy}" radius="${r_drum}" length="${l_drum}"
                   material="${material}"/>
    </link>
  </xacro:macro>

  <xacro:macro name="tube" params="name parent x0 length radius material">
    <xacro:property name="m_tube" value="${rho * length}"/>
    <link name="${name}">
      <inertial>
        <origin xyz="${x0 + length / 2} 0 0" rpy="0 0 0"/>
        <mass value="${m_tube}"/>
        <inertia ixx="${m_tube * radius**2}"
                 iyy="${m_tube * (radius**2 / 2 + length**2 / 12)}"
                 izz="${m_tube * (radius**2 / 2 + length**2 / 12)}" ixy="0" ixz="0" iyz="0"/>
      </inertial>
      <xacro:shape xyz="${x0 + length / 2} 0 0" rpy="${rpy_x}" radius="${radius}"
                   length="${length}" material="${material}"/>
    </link>
    <joint name="${name}_fixed" type="fixed">
      <parent link="${parent}"/>
      <child link="${name}"/>
    </joint>
  </xacro:macro>

  <xacro:macro name="motor" params="name parent child xyz axis effort">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${-2 * pi}" upper="${2 * pi}" effort="${effort}" velocity="4"/>
    </joint>
  </xacro:macro>

  <!-- A slide along x whose coordinate is the proximal-to-distal motor distance -->
  <xacro:macro name="slide" params="name parent distal">
    <link name="${distal}"/>
    <joint name="${name}" type="prismatic">
      <parent link="${parent}"/>
      <child link="${distal}"/>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="$(arg ext_min)" upper="$(arg ext_max)" effort="0" velocity="1"/>
    </joint>
    <xacro:tube name="${distal}_inner_tube" parent="${distal}" x0="${-inner}" length="${inner}"
                radius="${0.7 * r_tube}" material="steel"/>
  </xacro:macro>

  <!-- The platform the arm is mounted on: the fixed base (its collision box is an obstacle) -->
  <link name="platform">
    <visual>
      <origin xyz="0 0 ${-r_drum - side / 4}" rpy="0 0 0"/>
      <geometry><box size="${side} ${side} ${side / 2}"/></geometry>
      <material name="sand"/>
    </visual>
    <collision>
      <origin xyz="0 0 ${-r_drum - side / 4}" rpy="0 0 0"/>
      <geometry><box size="${side} ${side} ${side / 2}"/></geometry>
    </collision>
  </link>

  <xacro:motor name="base_yaw" parent="platform" child="turret" xyz="0 0 0" axis="0 0 1"
               effort="$(arg shoulder_effort)"/>
  <xacro:body name="turret" rpy="${rpy_z}" material="teal"/>
  <xacro:motor name="shoulder_pitch" parent="turret" child="boom1" xyz="0 0 $(arg mount_height)"
               axis="0 1 0" effort="$(arg shoulder_effort)"/>
  <xacro:body name="boom1" rpy="${rpy_y}" material="teal"/>
  <xacro:tube name="boom1_outer_tube" parent="boom1" x0="${r_drum}" length="${outer - r_drum}"
              radius="${r_tube}" material="red"/>
  <xacro:slide name="ext1" parent="boom1" distal="boom1_distal"/>

  <xacro:motor name="elbow_pitch" parent="boom1_distal" child="boom2" xyz="0 0 0" axis="0 1 0"
               effort="$(arg shoulder_effort)"/>
  <xacro:body name="boom2" rpy="${rpy_y}" material="teal"/>
  <xacro:tube name="boom2_outer_tube" parent="boom2" x0="${r_drum}" length="${outer - r_drum}"
              radius="${r_tube}" material="red"/>
  <!-- boom 2's cylinder: a twist about x at the elbow, then the slide -->
  <link name="boom2_collar">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="${0.5 * m_joint}"/>
      <inertia ixx="${i_joint}" iyy="${i_joint}" izz="${i_joint}" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="roll2" type="revolute">
    <parent link="boom2"/>
    <child link="boom2_collar"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="${-pi}" upper="${pi}" effort="0" velocity="4"/>
  </joint>
  <xacro:slide name="ext2" parent="boom2_collar" distal="boom2_distal"/>

  <xacro:motor name="wrist_pitch" parent="boom2_distal" child="wrist1" xyz="0 0 0" axis="0 1 0"
               effort="$(arg wrist_effort)"/>
  <xacro:body name="wrist1" rpy="${rpy_y}" material="teal"/>
  <joint name="knuckle" type="revolute">
    <parent link="wrist1"/>
    <child link="knuckle_body"/>
    <origin xyz="${step} 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-$(arg knuckle_limit)" upper="$(arg knuckle_limit)" effort="0" velocity="4"/>
  </joint>
  <xacro:body name="knuckle_body" rpy="${rpy_z}" material="sand"/>
  <xacro:motor name="wrist_yaw" parent="knuckle_body" child="wrist2" xyz="${step} 0 0"
               axis="0 0 1" effort="$(arg wrist_effort)"/>
  <xacro:body name="wrist2" rpy="${rpy_z}" material="teal"/>
  <xacro:motor name="wrist_roll" parent="wrist2" child="wrist3" xyz="${step} 0 0" axis="1 0 0"
               effort="$(arg wrist_effort)"/>
  <xacro:body name="wrist3" rpy="${rpy_x}" material="teal"/>
  <xacro:motor name="tool_pitch" parent="wrist3" child="tool_body" xyz="${step} 0 0"
               axis="0 1 0" effort="$(arg wrist_effort)"/>
  <xacro:body name="tool_body" rpy="${rpy_y}" material="teal"/>

  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="tool_body"/>
    <child link="tool"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
