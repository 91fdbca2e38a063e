<?xml version="1.0"?>
<package format="2">
  <name>skill_learning_models</name>
  <version>0.1.0</version>
  <description>FANUC LR Mate 200iD/7L and the testbed models of skill-learning (referenced as package://skill_learning_models/...).</description>
  <maintainer email="dev@skill-learning.invalid">skill-learning</maintainer>
  <license>BSD-3-Clause</license>
</package>
