<?xml version="1.0"?>
<!--
  n_four_bar: the N-four-bar mechanism of the IFToMM multibody benchmark library, problem A02
  ("N four-bar mechanism", M. Gonzalez, Laboratorio de Ingenieria Mecanica, Universidade da
  Coruna, 2005: lim.ii.udc.es/mbsbenchmark/dist/A02/A02_specification.xml). SI units.

  N four-bar windows made of 2N + 1 links, each a uniform thin rod of length L = 1 m and mass
  m = 1 kg (the specification's values, the defaults here), in the plane z = 0:
    crank i (i = 0..N), pinned to the ground at A_i = (i L, 0) by joint theta<i> (about z); its
      tip is the frame B<i>; theta<i> is the crank's angle from the world x axis [rad];
    coupler i (i = 0..N-1), pinned to crank i's tip by joint phi<i>; its far end, the frame
      coupler<i>_end, is closed on B<i+1> by a 2-D point closure (declared in the scenario).
  So 2N + 1 joints and 2N closure rows: 1 DOF where the closure rows are independent. On the
  parallelogram branch every crank has the same angle theta and every coupler translates
  (phi<i> = -theta). The windows are squares, so at theta = 0 and pi every link is horizontal:
  the closure rows lose N of their rank (the x rows vanish) and the mechanism has N + 1
  instantaneous DOF there (the benchmark's singular positions).

  Pinocchio's joint order (depth first as the URDF parser lists the children):
    theta0, phi0, theta1, phi1, ..., theta<N-1>, phi<N-1>, thetaN; read coordinates by name.
  The windows come from one recursive macro, N an xacro argument (an integer >= 1).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="n_four_bar">

  <xacro:arg name="N" default="40"/>
  <xacro:arg name="length" default="1.0"/>  <!-- L [m] -->
  <xacro:arg name="mass" default="1.0"/>    <!-- m [kg] per rod -->
  <xacro:property name="N" value="${int(float($(arg N)))}"/>
  <xacro:property name="L" value="$(arg length)"/>
  <xacro:property name="m" value="$(arg mass)"/>
  <!-- uniform thin rod along its x axis: m L^2 / 12 about its centre (y and z) -->
  <xacro:property name="i_rod" value="${m * L * L / 12.0}"/>
  <!-- No end stops: the cranks turn about ten times in 20 s (theta ~ -60 rad) -->
  <xacro:property name="q_lim" value="1000.0"/>

  <xacro:macro name="rod" params="name">
    <link name="${name}">
      <inertial>
        <origin xyz="${L / 2.0} 0 0" rpy="0 0 0"/>
        <mass value="${m}"/>
        <inertia ixx="0" ixy="0" ixz="0" iyy="${i_rod}" iyz="0" izz="${i_rod}"/>
      </inertial>
    </link>
  </xacro:macro>

  <xacro:macro name="revolute" params="name parent child x">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${x} 0 0" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${-q_lim}" upper="${q_lim}" effort="1000" velocity="1e4"/>
    </joint>
  </xacro:macro>

  <!-- a massless point (a frame) at the far end of a rod -->
  <xacro:macro name="tip" params="name parent">
    <link name="${name}"/>
    <joint name="${name}_fixed" type="fixed">
      <parent link="${parent}"/>
      <child link="${name}"/>
      <origin xyz="${L} 0 0" rpy="0 0 0"/>
    </joint>
  </xacro:macro>

  <!-- crank i and its tip B<i>; then, while i < N, coupler i and the next window -->
  <xacro:macro name="windows" params="i">
    <xacro:rod name="crank${i}"/>
    <xacro:revolute name="theta${i}" parent="ground" child="crank${i}" x="${i * L}"/>
    <xacro:tip name="B${i}" parent="crank${i}"/>
    <xacro:if value="${i &lt; N}">
      <xacro:rod name="coupler${i}"/>
      <xacro:revolute name="phi${i}" parent="crank${i}" child="coupler${i}" x="${L}"/>
      <xacro:tip name="coupler${i}_end" parent="coupler${i}"/>
      <xacro:windows i="${i + 1}"/>
    </xacro:if>
  </xacro:macro>

  <link name="ground"/>
  <xacro:windows i="0"/>
</robot>
