<?xml version="1.0"?>
<!--
  reconf6: the 6-DOF reconfigurable space manipulator with two lockable cylindrical joints
  (Merat, Aghili, Su). Canonical model of docs/PHYSICS.md section 2. SI units, radians.

  Joint order (depth first, as Pinocchio reads it), nq = nv = 10, every joint 1-DOF:
    th1, th2, cyl1_twist, cyl1_length, th3, cyl2_twist, cyl2_length, th4, th5, th6
  The passive coordinates psi = [L1, alpha1, L2, alpha2] are
    (cyl1_length, cyl1_twist, cyl2_length, cyl2_twist); cylN_length's coordinate *is* the
  distance between the two joints the link carries (its origin is put back at the proximal joint).

  Each telescoping link is an outer tube fixed to the proximal side and an inner tube fixed to the
  distal side; their masses (tube_density [kg/m] times length) are constant while L changes.
  Every active joint and each cylinder housing is a body of joint_mass [kg] with isotropic
  inertia joint_inertia [kg m^2], centred on its joint; housings sit at the end of the outer tube.

  Mass parts are separate links on fixed joints: Pinocchio lumps them into the moving body.
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="reconf6">

  <!-- Geometry [m] -->
  <xacro:arg name="d1" default="0.2"/>             <!-- th1 -> th2 along base z -->
  <xacro:arg name="d4" default="0.2"/>             <!-- th4 -> th5 along the th4 axis (y) -->
  <xacro:arg name="d5" default="0.2"/>             <!-- th5 -> th6 along the th5 axis (z) -->
  <xacro:arg name="d6" default="0.1"/>             <!-- th6 -> ee along the th6 axis (x) -->
  <xacro:arg name="outer_length" default="0.95"/>  <!-- outer tube, proximal joint -> housing -->
  <xacro:arg name="inner_length" default="1.0"/>   <!-- inner tube, ends at the distal joint -->
  <xacro:arg name="tube_radius" default="0.04"/>   <!-- thin-walled tube radius -->
  <xacro:arg name="housing_length" default="0.1"/> <!-- axial length of a cylinder housing -->
  <xacro:arg name="length_min" default="0.9"/>     <!-- lower limit of L1, L2 -->
  <xacro:arg name="length_max" default="2.0"/>     <!-- upper limit of L1, L2 -->
  <xacro:arg name="angle_limit" default="6.283185307179586"/>  <!-- |joint angle| limit [rad] -->
  <!-- Mass -->
  <xacro:arg name="tube_density" default="1.0"/>   <!-- linear density of the tubes [kg/m] -->
  <xacro:arg name="joint_mass" default="2.0"/>     <!-- each joint body and housing [kg] -->
  <xacro:arg name="joint_inertia" default="0.003"/><!-- isotropic, about its centre [kg m^2] -->
  <!-- Motor torque limits, the URDF effort of the active joints [N m]: peak torques of harmonic-
       drive joint actuators of a small (20 kg, 4 m reach) space arm. The unfold needs at most
       15 N m (th1) and 10 N m (th5); the controller clips at these (scenario control.saturate). -->
  <xacro:arg name="shoulder_effort" default="50.0"/> <!-- th1, th2, th3 (and ext pitches) -->
  <xacro:arg name="wrist_effort" default="20.0"/>    <!-- th4, th5, th6 -->
  <!-- Satellite (visual only: the base is fixed) [m] -->
  <xacro:arg name="satellite_size" default="1.2"/>
  <!-- Model-size studies only (`python -m reconfsim bench`): this many extra modules, each a pitch
       joint ext<k>_pitch and a cylindrical joint cylx<k>, between link 2 and th4 (nv = 10 + 3k).
       The reconfiguration arm itself needs 0. -->
  <xacro:arg name="extra_modules" default="0"/>

  <xacro:property name="d1" value="$(arg d1)"/>
  <xacro:property name="d4" value="$(arg d4)"/>
  <xacro:property name="d5" value="$(arg d5)"/>
  <xacro:property name="d6" value="$(arg d6)"/>
  <xacro:property name="outer" value="$(arg outer_length)"/>
  <xacro:property name="inner" value="$(arg inner_length)"/>
  <xacro:property name="r_tube" value="$(arg tube_radius)"/>
  <xacro:property name="l_housing" value="$(arg housing_length)"/>
  <xacro:property name="rho" value="$(arg tube_density)"/>
  <xacro:property name="m_joint" value="$(arg joint_mass)"/>
  <xacro:property name="i_joint" value="$(arg joint_inertia)"/>
  <xacro:property name="q_lim" value="$(arg angle_limit)"/>
  <xacro:property name="sat" value="$(arg satellite_size)"/>
  <!-- Joint body drawn as a drum of this size [m] -->
  <xacro:property name="r_drum" value="${2.0 * r_tube}"/>
  <xacro:property name="l_drum" value="${3.0 * r_tube}"/>

  <material name="grey"><color rgba="0.55 0.57 0.60 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.10 1"/></material>
  <material name="blue"><color rgba="0.20 0.45 0.85 1"/></material>
  <material name="gold"><color rgba="0.85 0.70 0.25 1"/></material>

  <!-- rpy that turns a URDF cylinder (along z) onto the given axis -->
  <xacro:property name="rpy_x" value="0 ${pi / 2} 0"/>
  <xacro:property name="rpy_y" value="${pi / 2} 0 0"/>
  <xacro:property name="rpy_z" value="0 0 0"/>

  <xacro:macro name="drum" params="xyz rpy radius length material">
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

  <!-- A link carrying one joint body (mass centred on its frame origin) drawn about `axis` -->
  <xacro:macro name="joint_body_link" params="name rpy material">
    <link name="${name}">
      <inertial>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <mass value="${m_joint}"/>
        <inertia ixx="${i_joint}" iyy="${i_joint}" izz="${i_joint}" ixy="0" ixz="0" iyz="0"/>
      </inertial>
      <xacro:drum xyz="0 0 0" rpy="${rpy}" radius="${r_drum}" length="${l_drum}"
                  material="${material}"/>
    </link>
  </xacro:macro>

  <!-- A thin-walled tube along x from x0 to x0 + length, fixed to `parent` -->
  <xacro:macro name="tube" params="name parent x0 length radius material">
    <xacro:property name="m_tube" value="${rho * length}"/>
    <link name="${name}">
      <inertial>
        <origin xyz="${x0 + length / 2} 0 0" rpy="0 0 0"/>
        <mass value="${m_tube}"/>
        <inertia ixx="${m_tube * r_tube**2}"
                 iyy="${m_tube * (r_tube**2 / 2 + length**2 / 12)}"
                 izz="${m_tube * (r_tube**2 / 2 + length**2 / 12)}" ixy="0" ixz="0" iyz="0"/>
      </inertial>
      <xacro:drum xyz="${x0 + length / 2} 0 0" rpy="${rpy_x}" radius="${radius}"
                  length="${length}" material="${material}"/>
    </link>
    <joint name="${name}_fixed" type="fixed">
      <parent link="${parent}"/>
      <child link="${name}"/>
    </joint>
  </xacro:macro>

  <xacro:macro name="revolute" params="name parent child xyz axis effort:=$(arg shoulder_effort)">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${xyz}" rpy="0 0 0"/>
      <axis xyz="${axis}"/>
      <limit lower="${-q_lim}" upper="${q_lim}" effort="${effort}" velocity="5"/>
    </joint>
  </xacro:macro>

  <!-- A lockable cylindrical joint: twist about x at the housing, then a slide along x whose
       coordinate is the proximal-to-distal joint distance L. -->
  <xacro:macro name="cylinder_joint" params="n parent distal">
    <link name="cyl${n}_housing">
      <inertial>
        <origin xyz="0 0 0" rpy="0 0 0"/>
        <mass value="${m_joint}"/>
        <inertia ixx="${i_joint}" iyy="${i_joint}" izz="${i_joint}" ixy="0" ixz="0" iyz="0"/>
      </inertial>
      <xacro:drum xyz="0 0 0" rpy="${rpy_x}" radius="${1.6 * r_tube}" length="${l_housing}"
                  material="gold"/>
    </link>
    <joint name="cyl${n}_twist" type="revolute">
      <parent link="${parent}"/>
      <child link="cyl${n}_housing"/>
      <origin xyz="${outer} 0 0" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="${-q_lim}" upper="${q_lim}" effort="0" velocity="5"/>
    </joint>
    <link name="${distal}"/>
    <joint name="cyl${n}_length" type="prismatic">
      <parent link="cyl${n}_housing"/>
      <child link="${distal}"/>
      <origin xyz="${-outer} 0 0" rpy="0 0 0"/>
      <axis xyz="1 0 0"/>
      <limit lower="$(arg length_min)" upper="$(arg length_max)" effort="0" velocity="1"/>
    </joint>
    <xacro:tube name="${distal}_inner_tube" parent="${distal}" x0="${-inner}" length="${inner}"
                radius="${0.75 * r_tube}" material="grey"/>
  </xacro:macro>

  <!-- Satellite: the fixed base B (Pinocchio's universe) -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 ${-r_drum - sat / 4}" rpy="0 0 0"/>
      <geometry><box size="${sat} ${sat} ${sat / 2}"/></geometry>
      <material name="gold"/>
    </visual>
    <collision>
      <origin xyz="0 0 ${-r_drum - sat / 4}" rpy="0 0 0"/>
      <geometry><box size="${sat} ${sat} ${sat / 2}"/></geometry>
    </collision>
  </link>

  <xacro:revolute name="th1" parent="base_link" child="shoulder_yaw" xyz="0 0 0" axis="0 0 1"/>
  <xacro:joint_body_link name="shoulder_yaw" rpy="${rpy_z}" material="blue"/>

  <xacro:revolute name="th2" parent="shoulder_yaw" child="link1" xyz="0 0 ${d1}" axis="0 1 0"/>
  <xacro:joint_body_link name="link1" rpy="${rpy_y}" material="blue"/>
  <xacro:tube name="link1_outer_tube" parent="link1" x0="0" length="${outer}" radius="${r_tube}"
              material="orange"/>
  <xacro:cylinder_joint n="1" parent="link1" distal="link1_distal"/>

  <xacro:revolute name="th3" parent="link1_distal" child="link2" xyz="0 0 0" axis="0 1 0"/>
  <xacro:joint_body_link name="link2" rpy="${rpy_y}" material="blue"/>
  <xacro:tube name="link2_outer_tube" parent="link2" x0="0" length="${outer}" radius="${r_tube}"
              material="orange"/>
  <xacro:cylinder_joint n="2" parent="link2" distal="link2_distal"/>

  <!-- k extra modules (k = extra_modules, counted down), each like link 2 -->
  <xacro:macro name="extra_module" params="k parent">
    <xacro:if value="${k > 0}">
      <xacro:revolute name="ext${k}_pitch" parent="${parent}" child="ext${k}" xyz="0 0 0"
                      axis="0 1 0"/>
      <xacro:joint_body_link name="ext${k}" rpy="${rpy_y}" material="blue"/>
      <xacro:tube name="ext${k}_outer_tube" parent="ext${k}" x0="0" length="${outer}"
                  radius="${r_tube}" material="orange"/>
      <xacro:cylinder_joint n="x${k}" parent="ext${k}" distal="ext${k}_distal"/>
      <xacro:extra_module k="${k - 1}" parent="ext${k}_distal"/>
    </xacro:if>
  </xacro:macro>
  <xacro:property name="n_extra" value="${int($(arg extra_modules))}"/>
  <xacro:extra_module k="${n_extra}" parent="link2_distal"/>

  <xacro:revolute name="th4" parent="${'ext1_distal' if n_extra > 0 else 'link2_distal'}"
                  child="wrist_pitch" xyz="0 0 0" axis="0 1 0"
                  effort="$(arg wrist_effort)"/>
  <xacro:joint_body_link name="wrist_pitch" rpy="${rpy_y}" material="blue"/>
  <xacro:revolute name="th5" parent="wrist_pitch" child="wrist_yaw" xyz="0 ${d4} 0" axis="0 0 1"
                  effort="$(arg wrist_effort)"/>
  <xacro:joint_body_link name="wrist_yaw" rpy="${rpy_z}" material="blue"/>
  <xacro:revolute name="th6" parent="wrist_yaw" child="wrist_roll" xyz="0 0 ${d5}" axis="1 0 0"
                  effort="$(arg wrist_effort)"/>
  <xacro:joint_body_link name="wrist_roll" rpy="${rpy_x}" material="blue"/>

  <!-- The docking frame EE, d6 along the th6 axis -->
  <link name="ee"/>
  <joint name="ee_joint" type="fixed">
    <parent link="wrist_roll"/>
    <child link="ee"/>
    <origin xyz="${d6} 0 0" rpy="0 0 0"/>
  </joint>
</robot>
