<!--
  Trellis humanoid: a 1.74 m adult written for this project (Apache-2.0).
  World Z up; in the zero pose the subject stands upright facing +x, its left side toward +y,
  arms hanging. The root is a free joint at the pelvis; every other joint is a hinge, grouped
  in twos and threes where an anatomical joint has several axes, so that each axis carries
  its own realistic limit (a MuJoCo ball joint can only limit a cone).
  Markers are sites named after the marker, about 1 cm off the skin of the body that carries
  them; scenes/markersets.toml chooses which sites form a marker set.
  Geoms are capsules, spheres and one ellipsoid (the chest): the shapes the simulator ray-casts
  with Embree and the tracker tests analytically.
-->
<mujoco model="trellis_humanoid">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.01" gravity="0 0 -9.81"/>
  <default>
    <joint limited="true" damping="1" armature="0.01"/>
    <geom contype="0" conaffinity="0" density="1000" rgba="0.8 0.6 0.5 1"/>
    <site size="0.008" rgba="1 1 1 1"/>
  </default>
  <worldbody>
    <body name="pelvis" pos="0 0 0.98">
      <freejoint name="root"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.085 0 0 0.085 0" size="0.09"/>
      <site name="LHIP" pos="0 0.175 -0.06"/>
      <site name="RHIP" pos="0 -0.175 -0.06"/>
      <site name="LASI" pos="0.09 0.12 0.03"/>
      <site name="RASI" pos="0.09 -0.12 0.03"/>
      <site name="LPSI" pos="-0.1 0.05 0.03"/>
      <site name="RPSI" pos="-0.1 -0.05 0.03"/>

      <body name="torso" pos="0 0 0.08">
        <joint name="abdomen_x" axis="1 0 0" range="-30 30"/>
        <joint name="abdomen_y" axis="0 1 0" range="-30 75"/>
        <joint name="abdomen_z" axis="0 0 1" range="-45 45"/>
        <geom name="abdomen" type="capsule" fromto="0 -0.075 0.06 0 0.075 0.06" size="0.085"/>
        <geom name="chest" type="ellipsoid" pos="0 0 0.26" size="0.11 0.15 0.17"/>
        <geom name="lshoulder" type="sphere" pos="0 0.18 0.40" size="0.05"/>
        <geom name="rshoulder" type="sphere" pos="0 -0.18 0.40" size="0.05"/>
        <site name="LSHO" pos="0 0.185 0.46"/>
        <site name="RSHO" pos="0 -0.185 0.46"/>
        <site name="C7" pos="-0.07 0 0.44"/>
        <site name="T10" pos="-0.115 0 0.2"/>
        <site name="CLAV" pos="0.085 0 0.4"/>
        <site name="STRN" pos="0.12 0 0.24"/>
        <site name="RBAK" pos="-0.1 -0.09 0.3"/>
        <site name="LSCP" pos="-0.1 0.1 0.38"/>

        <body name="head" pos="0 0 0.46">
          <joint name="neck_x" axis="1 0 0" range="-40 40"/>
          <joint name="neck_y" axis="0 1 0" range="-50 60"/>
          <joint name="neck_z" axis="0 0 1" range="-70 70"/>
          <geom name="neck" type="capsule" fromto="0 0 0 0 0 0.06" size="0.05"/>
          <geom name="head" type="sphere" pos="0.01 0 0.12" size="0.1"/>
          <site name="HEAD" pos="0.01 0 0.23"/>
          <site name="LFHD" pos="0.09 0.05 0.165"/>
          <site name="RFHD" pos="0.09 -0.05 0.165"/>
          <site name="LBHD" pos="-0.075 0.05 0.165"/>
          <site name="RBHD" pos="-0.075 -0.05 0.165"/>
        </body>

        <body name="l_upper_arm" pos="0 0.18 0.40">
          <joint name="l_shoulder_abd" axis="1 0 0" range="-20 170"/>
          <joint name="l_shoulder_flex" axis="0 -1 0" range="-60 170"/>
          <joint name="l_shoulder_rot" axis="0 0 1" range="-80 80"/>
          <geom name="l_upper_arm" type="capsule" fromto="0 0 -0.05 0 0 -0.26" size="0.045"/>
          <site name="LUPA" pos="-0.02 0.055 -0.15"/>
          <site name="LELB" pos="0 0.055 -0.29"/>
          <site name="LUPB" pos="0.055 0.01 -0.2"/>
          <body name="l_forearm" pos="0 0 -0.29">
            <joint name="l_elbow" axis="0 -1 0" range="0 150"/>
            <geom name="l_forearm" type="capsule" fromto="0 0 -0.02 0 0 -0.24" size="0.038"/>
            <geom name="l_hand" type="sphere" pos="0 0 -0.33" size="0.045"/>
            <site name="LFRM" pos="-0.04 0.03 -0.12"/>
            <site name="LWRA" pos="0 0.045 -0.26"/>
            <site name="LWRB" pos="0 -0.045 -0.26"/>
            <site name="LFIN" pos="0 0 -0.385"/>
            <site name="LFRB" pos="0.045 0.01 -0.08"/>
          </body>
        </body>

        <body name="r_upper_arm" pos="0 -0.18 0.40">
          <joint name="r_shoulder_abd" axis="-1 0 0" range="-20 170"/>
          <joint name="r_shoulder_flex" axis="0 -1 0" range="-60 170"/>
          <joint name="r_shoulder_rot" axis="0 0 -1" range="-80 80"/>
          <geom name="r_upper_arm" type="capsule" fromto="0 0 -0.05 0 0 -0.26" size="0.045"/>
          <site name="RUPA" pos="-0.02 -0.055 -0.15"/>
          <site name="RELB" pos="0 -0.055 -0.29"/>
          <site name="RUPB" pos="0.055 -0.01 -0.2"/>
          <body name="r_forearm" pos="0 0 -0.29">
            <joint name="r_elbow" axis="0 -1 0" range="0 150"/>
            <geom name="r_forearm" type="capsule" fromto="0 0 -0.02 0 0 -0.24" size="0.038"/>
            <geom name="r_hand" type="sphere" pos="0 0 -0.33" size="0.045"/>
            <site name="RFRM" pos="-0.04 -0.03 -0.12"/>
            <site name="RWRA" pos="0 -0.045 -0.26"/>
            <site name="RWRB" pos="0 0.045 -0.26"/>
            <site name="RFIN" pos="0 0 -0.385"/>
            <site name="RFRB" pos="0.045 -0.01 -0.08"/>
          </body>
        </body>
      </body>

      <body name="l_thigh" pos="0 0.09 -0.06">
        <joint name="l_hip_abd" axis="1 0 0" range="-30 60"/>
        <joint name="l_hip_flex" axis="0 -1 0" range="-30 120"/>
        <joint name="l_hip_rot" axis="0 0 1" range="-45 45"/>
        <geom name="l_thigh" type="capsule" fromto="0 0 -0.02 0 0 -0.39" size="0.07"/>
        <site name="LTHI" pos="0.02 0.08 -0.22"/>
        <site name="LKNE" pos="0 0.075 -0.42"/>
        <site name="LTHB" pos="0.08 0 -0.12"/>
        <body name="l_shin" pos="0 0 -0.42">
          <joint name="l_knee" axis="0 1 0" range="0 150"/>
          <geom name="l_shin" type="capsule" fromto="0 0 -0.02 0 0 -0.37" size="0.05"/>
          <site name="LTIB" pos="0.02 0.06 -0.2"/>
          <site name="LANK" pos="0 0.06 -0.41"/>
          <site name="LTIF" pos="0.06 0 -0.12"/>
          <body name="l_foot" pos="0 0 -0.41">
            <joint name="l_ankle" axis="0 -1 0" range="-50 25"/>
            <geom name="l_foot" type="capsule" fromto="-0.04 0 -0.045 0.14 0 -0.05" size="0.035"/>
            <site name="LHEE" pos="-0.085 0 -0.045"/>
            <site name="LTOE" pos="0.12 0 -0.005"/>
            <site name="LMT5" pos="0.07 0.045 -0.045"/>
          </body>
        </body>
      </body>

      <body name="r_thigh" pos="0 -0.09 -0.06">
        <joint name="r_hip_abd" axis="-1 0 0" range="-30 60"/>
        <joint name="r_hip_flex" axis="0 -1 0" range="-30 120"/>
        <joint name="r_hip_rot" axis="0 0 -1" range="-45 45"/>
        <geom name="r_thigh" type="capsule" fromto="0 0 -0.02 0 0 -0.39" size="0.07"/>
        <site name="RTHI" pos="0.02 -0.08 -0.22"/>
        <site name="RKNE" pos="0 -0.075 -0.42"/>
        <site name="RTHB" pos="0.08 0 -0.12"/>
        <body name="r_shin" pos="0 0 -0.42">
          <joint name="r_knee" axis="0 1 0" range="0 150"/>
          <geom name="r_shin" type="capsule" fromto="0 0 -0.02 0 0 -0.37" size="0.05"/>
          <site name="RTIB" pos="0.02 -0.06 -0.2"/>
          <site name="RANK" pos="0 -0.06 -0.41"/>
          <site name="RTIF" pos="0.06 0 -0.12"/>
          <body name="r_foot" pos="0 0 -0.41">
            <joint name="r_ankle" axis="0 -1 0" range="-50 25"/>
            <geom name="r_foot" type="capsule" fromto="-0.04 0 -0.045 0.14 0 -0.05" size="0.035"/>
            <site name="RHEE" pos="-0.085 0 -0.045"/>
            <site name="RTOE" pos="0.12 0 -0.005"/>
            <site name="RMT5" pos="0.07 -0.045 -0.045"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
