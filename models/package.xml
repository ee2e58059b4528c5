<?xml version="1.0"?>
<package format="2">
  <name>sgi_drake</name>
  <version>0.1.0</version>
  <description>Models of sgi-drake: the DLR/HIT Hand II and the paper's grasped objects.</description>
  <maintainer email="dev@sgi-drake.invalid">sgi-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
