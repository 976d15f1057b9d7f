<?xml version="1.0"?>
<!--
  andrews: Andrews' squeezing mechanism, seven rigid bodies in the plane z = 0, with the parameters
  of the "Test Set for IVP Solvers" (Mazzia and Iavernaro, problem ANDREWS; Hairer and Wanner,
  Solving ODEs II, Sec. VII.7; read from rforge/bvpsolve pkg/deTestSet/src/Ex_andrews.f). SI units.

  Three planar revolute chains from the ground (every axis is z):
    beta    (ground O = origin) -> k1, the crank;   theta (k1, at rr) -> k2, the rod to point E
    gamma   (ground B)          -> k3, the triangle carrying the spring point D
    delta   (ground A)          -> k5;              phi   (k5, at zt) -> k4
    epsilon (ground A)          -> k7;              omega (k7, at u)  -> k6
  Pinocchio's joint order (nq = nv = 7, depth first as the URDF parser lists the children):
    beta, theta, delta, phi, epsilon, omega, gamma; read coordinates by joint name.
  Loop closures (declared in the scenario, not here): rod_E coincides with k3_E, k4_E and k6_E
  (three 2-D point closures, x and y); the spring joins k3_D and the ground point C.

  Every link's x axis points from its joint to the next point of the chain, so each joint
  coordinate is the Test Set's coordinate plus a fixed offset [rad]:
    beta = beta_TS,  theta = Theta_TS + pi,  gamma = gamma_TS - pi/2,  delta = delta_TS,
    phi = Phi_TS - pi/2,  epsilon = epsilon_TS - pi/2,  omega = Omega_TS + pi/2.
  With this map the position of every point, hence the constraint g(q) and its Jacobian G, is the
  Test Set's exactly, and the mass matrix M(q) is the Test Set's (tests/test_mechanisms.py checks
  both against the published formulas at random q).

  Mass properties: body k has mass m_k and inertia i_k about its centre of mass (izz); each centre
  sits where the Test Set's M(q) puts it: k1 at ra along the crank, k2 at da from the crank pin
  towards E, k4 at e - ea from its joint towards E, k6 at zf - fa from its joint towards E; k3, k5
  and k7 turn about fixed pivots, so only their distances sqrt(sa^2 + sb^2), sqrt(ta^2 + tb^2),
  sqrt(ua^2 + ub^2) enter M: they sit at (sa, sb), (ta, tb), (ua, ub) in the link frame.
  ixx = iyy = izz (unused: the motion is planar).
-->
<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="andrews">

  <!-- The Test Set's parameters (Ex_andrews.f) -->
  <xacro:property name="m1" value="0.04325"/>
  <xacro:property name="m2" value="0.00365"/>
  <xacro:property name="m3" value="0.02373"/>
  <xacro:property name="m4" value="0.00706"/>
  <xacro:property name="m5" value="0.07050"/>
  <xacro:property name="m6" value="0.00706"/>
  <xacro:property name="m7" value="0.05498"/>
  <xacro:property name="i1" value="2.194e-6"/>
  <xacro:property name="i2" value="4.410e-7"/>
  <xacro:property name="i3" value="5.255e-6"/>
  <xacro:property name="i4" value="5.667e-7"/>
  <xacro:property name="i5" value="1.169e-5"/>
  <xacro:property name="i6" value="5.667e-7"/>
  <xacro:property name="i7" value="1.912e-5"/>
  <xacro:property name="xa" value="-0.06934"/>
  <xacro:property name="ya" value="-0.00227"/>
  <xacro:property name="xb" value="-0.03635"/>
  <xacro:property name="yb" value="0.03273"/>
  <xacro:property name="xc" value="0.014"/>
  <xacro:property name="yc" value="0.072"/>
  <xacro:property name="d" value="28e-3"/>
  <xacro:property name="da" value="115e-4"/>
  <xacro:property name="e_" value="2e-2"/>  <!-- the Test Set's e (xacro reserves e) -->
  <xacro:property name="ea" value="1421e-5"/>
  <xacro:property name="rr" value="7e-3"/>
  <xacro:property name="ra" value="92e-5"/>
  <xacro:property name="ss" value="35e-3"/>
  <xacro:property name="sa" value="1874e-5"/>
  <xacro:property name="sb" value="1043e-5"/>
  <xacro:property name="sc" value="18e-3"/>
  <xacro:property name="sd" value="2e-2"/>
  <xacro:property name="ta" value="2308e-5"/>
  <xacro:property name="tb" value="916e-5"/>
  <xacro:property name="u" value="4e-2"/>
  <xacro:property name="ua" value="1228e-5"/>
  <xacro:property name="ub" value="449e-5"/>
  <xacro:property name="zf" value="2e-2"/>
  <xacro:property name="zt" value="4e-2"/>
  <xacro:property name="fa" value="1421e-5"/>

  <!-- No end stops: the crank turns many times (beta reaches 15.8 rad by t = 0.03 s) -->
  <xacro:property name="q_lim" value="1000.0"/>

  <xacro:macro name="body" params="name mass izz cx cy">
    <link name="${name}">
      <inertial>
        <origin xyz="${cx} ${cy} 0" rpy="0 0 0"/>
        <mass value="${mass}"/>
        <inertia ixx="${izz}" ixy="0" ixz="0" iyy="${izz}" iyz="0" izz="${izz}"/>
      </inertial>
    </link>
  </xacro:macro>

  <xacro:macro name="revolute" params="name parent child x y">
    <joint name="${name}" type="revolute">
      <parent link="${parent}"/>
      <child link="${child}"/>
      <origin xyz="${x} ${y} 0" rpy="0 0 0"/>
      <axis xyz="0 0 1"/>
      <limit lower="${-q_lim}" upper="${q_lim}" effort="1000" velocity="1e4"/>
    </joint>
  </xacro:macro>

  <!-- a massless point (a frame) fixed to a link -->
  <xacro:macro name="point" params="name parent x y">
    <link name="${name}"/>
    <joint name="${name}_fixed" type="fixed">
      <parent link="${parent}"/>
      <child link="${name}"/>
      <origin xyz="${x} ${y} 0" rpy="0 0 0"/>
    </joint>
  </xacro:macro>

  <link name="ground"/>
  <xacro:point name="C" parent="ground" x="${xc}" y="${yc}"/>

  <xacro:body name="k1" mass="${m1}" izz="${i1}" cx="${ra}" cy="0"/>
  <xacro:revolute name="beta" parent="ground" child="k1" x="0" y="0"/>
  <xacro:body name="k2" mass="${m2}" izz="${i2}" cx="${da}" cy="0"/>
  <xacro:revolute name="theta" parent="k1" child="k2" x="${rr}" y="0"/>
  <xacro:point name="rod_E" parent="k2" x="${d}" y="0"/>

  <xacro:body name="k3" mass="${m3}" izz="${i3}" cx="${sa}" cy="${sb}"/>
  <xacro:revolute name="gamma" parent="ground" child="k3" x="${xb}" y="${yb}"/>
  <xacro:point name="k3_E" parent="k3" x="${ss}" y="0"/>
  <xacro:point name="k3_D" parent="k3" x="${sc}" y="${sd}"/>

  <xacro:body name="k5" mass="${m5}" izz="${i5}" cx="${ta}" cy="${tb}"/>
  <xacro:revolute name="delta" parent="ground" child="k5" x="${xa}" y="${ya}"/>
  <xacro:body name="k4" mass="${m4}" izz="${i4}" cx="${e_ - ea}" cy="0"/>
  <xacro:revolute name="phi" parent="k5" child="k4" x="${zt}" y="0"/>
  <xacro:point name="k4_E" parent="k4" x="${e_}" y="0"/>

  <xacro:body name="k7" mass="${m7}" izz="${i7}" cx="${ua}" cy="${ub}"/>
  <xacro:revolute name="epsilon" parent="ground" child="k7" x="${xa}" y="${ya}"/>
  <xacro:body name="k6" mass="${m6}" izz="${i6}" cx="${zf - fa}" cy="0"/>
  <xacro:revolute name="omega" parent="k7" child="k6" x="${u}" y="0"/>
  <xacro:point name="k6_E" parent="k6" x="${zf}" y="0"/>
</robot>
