<?xml version="1.0"?>
<!-- FANUC LR Mate 200iD/7L, written from the published ROS-Industrial lrmate200id7l_macro.xacro and FANUC
     fanuc_description (joint origins, axes, limits, masses, inertias).
     Geometry: the ROS-Industrial fanuc_lrmate200id_support link meshes (models/meshes/fanuc_lrmate200id7l/, BSD,
     see its README.md and LICENSE), each in its link frame at origin 0. Visual: the mesh. Collision: one
     drake:declare_convex per link, a convex polytope of at most 128 vertices that contains the link's mesh
     (python -m models.make_collision_hulls). link_6's mesh is the Ø40 x 6 mm flange disc.
     Link frames are parallel to base_link at q = 0. URDF J3 convention (not the controller's coupled J2/J3). -->
<robot name="fanuc_lrmate200id7l" xmlns:drake="http://drake.mit.edu">
  <material name="fanuc_yellow"><color rgba="0.96 0.76 0.13 1"/></material>
  <material name="fanuc_dark"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base_link">
    <inertial><origin xyz="-0.0146 -0.000342 0.0796" rpy="0 0 0"/><mass value="5.09"/><inertia ixx="0.0241" iyy="0.0294" izz="0.0309" ixy="-0.000552" ixz="0.000285" iyz="-0.000117"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/base_link.obj"/></geometry><material name="fanuc_dark"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/base_link.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_1">
    <inertial><origin xyz="0.0287 0.000102 -0.0547" rpy="0 0 0"/><mass value="5.41"/><inertia ixx="0.0401" iyy="0.0291" izz="0.031" ixy="2.29e-05" ixz="-0.0053" iyz="0.000117"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_1.obj"/></geometry><material name="fanuc_yellow"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_1.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_2">
    <inertial><origin xyz="-0.00311 -0.00124 0.217" rpy="0 0 0"/><mass value="10.9"/><inertia ixx="0.28" iyy="0.255" izz="0.0511" ixy="3.24e-05" ixz="0.000718" iyz="-0.00195"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_2.obj"/></geometry><material name="fanuc_yellow"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_2.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_3">
    <inertial><origin xyz="0.00887 -0.0000626 0.0171" rpy="0 0 0"/><mass value="2.07"/><inertia ixx="0.00562" iyy="0.0064" izz="0.00643" ixy="-4.42e-05" ixz="-0.000598" iyz="-4.43e-05"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_3.obj"/></geometry><material name="fanuc_yellow"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_3.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_4">
    <inertial><origin xyz="0.266 0.00354 0.00226" rpy="0 0 0"/><mass value="3.07"/><inertia ixx="0.00511" iyy="0.0347" izz="0.0346" ixy="-9.22e-06" ixz="3.12e-05" iyz="-9.6e-06"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_4.obj"/></geometry><material name="fanuc_yellow"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_4.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_5">
    <inertial><origin xyz="0.0177 0.0025 -4.19e-6" rpy="0 0 0"/><mass value="0.428"/><inertia ixx="0.000326" iyy="0.000578" izz="0.000542" ixy="1.79e-05" ixz="-2.01e-08" iyz="-1.65e-08"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_5.obj"/></geometry><material name="fanuc_yellow"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_5.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <link name="link_6">
    <inertial><origin xyz="-0.006 0 0" rpy="0 0 0"/><mass value="0.0129"/><inertia ixx="2.64e-06" iyy="1.48e-06" izz="1.48e-06" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/visual/link_6.obj"/></geometry><material name="fanuc_dark"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="package://skill_learning_models/meshes/fanuc_lrmate200id7l/collision/link_6.obj"><drake:declare_convex/></mesh></geometry></collision>
  </link>
  <joint name="joint_1" type="revolute"><parent link="base_link"/><child link="link_1"/><origin xyz="0 0 0.330" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.96706" upper="2.96706" velocity="6.457718" effort="600"/></joint>
  <joint name="joint_2" type="revolute"><parent link="link_1"/><child link="link_2"/><origin xyz="0.050 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-1.745329" upper="2.530727" velocity="5.410521" effort="600"/></joint>
  <joint name="joint_3" type="revolute"><parent link="link_2"/><child link="link_3"/><origin xyz="0 0 0.440" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-1.22173" upper="3.717551" velocity="7.15585" effort="300"/></joint>
  <joint name="joint_4" type="revolute"><parent link="link_3"/><child link="link_4"/><origin xyz="0 0 0.035" rpy="0 0 0"/><axis xyz="-1 0 0"/><limit lower="-3.316126" upper="3.316126" velocity="9.599311" effort="70"/></joint>
  <joint name="joint_5" type="revolute"><parent link="link_4"/><child link="link_5"/><origin xyz="0.420 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/><limit lower="-2.181662" upper="2.181662" velocity="9.512044" effort="40"/></joint>
  <joint name="joint_6" type="revolute"><parent link="link_5"/><child link="link_6"/><origin xyz="0.080 0 0" rpy="0 0 0"/><axis xyz="-1 0 0"/><limit lower="-6.283185" upper="6.283185" velocity="17.453293" effort="20"/></joint>
  <link name="flange"/>
  <joint name="link_6-flange" type="fixed"><parent link="link_6"/><child link="flange"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <!-- tool0: flange rotated by rpy (pi, -pi/2, 0), so tool z points out of the flange -->
  <link name="tool0"/>
  <joint name="flange-tool0" type="fixed"><parent link="flange"/><child link="tool0"/><origin xyz="0 0 0" rpy="3.141592653589793 -1.5707963267948966 0"/></joint>
  <!-- One actuator per joint (Drake's URDF parser makes actuators from transmissions); named as its joint. -->
  <transmission name="joint_1_transmission" type="SimpleTransmission"><actuator name="joint_1"/><joint name="joint_1"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission name="joint_2_transmission" type="SimpleTransmission"><actuator name="joint_2"/><joint name="joint_2"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission name="joint_3_transmission" type="SimpleTransmission"><actuator name="joint_3"/><joint name="joint_3"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission name="joint_4_transmission" type="SimpleTransmission"><actuator name="joint_4"/><joint name="joint_4"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission name="joint_5_transmission" type="SimpleTransmission"><actuator name="joint_5"/><joint name="joint_5"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission name="joint_6_transmission" type="SimpleTransmission"><actuator name="joint_6"/><joint name="joint_6"/><mechanicalReduction>1</mechanicalReduction></transmission>
</robot>
