<!--
  Scene: the soft tool, a compliant tissue block pressing its tip with the
  scenario's force f(t), a floor, lights and cameras. The tissue's compliance is
  the contact's: a spring K (N/m) and damper B (N s/m) in SI, from which the
  generator writes solref using the compiled contact's inverse weight (README).
-->
<mujoco model="soft_tool_scene">
  <include file="soft_tool.xml"/>

  <statistic center="0 0 0.3" extent="0.8"/>
  <visual>
    <!-- Software rendering (llvmpipe): a small shadow map and no multisampling. -->
    <quality shadowsize="1024" offsamples="0"/>
    <global offwidth="1920" offheight="1080"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>

  <custom>
    <!-- Tissue contact stiffness K (N/m) and damping B (N s/m). -->
    <numeric name="tissue_stiffness" data="2000"/>
    <numeric name="tissue_damping" data="20"/>
    <!-- Sliding friction between tip and tissue; 0 means frictionless contact (condim 1). -->
    <numeric name="tissue_friction" data="0"/>
    <!-- The fixed rung's friction: wet soft tissue on stainless steel, the upper end of
         0.007-0.054 measured between a steel sled and small-bowel mucosa (Tribology
         Letters 51:377-383, 2013); dry soft tissue reaches about 0.3 (bone on muscle,
         J. Biomech. Eng. 132:084502, 2010). -->
    <numeric name="fixed_friction" data="0.05"/>
    <!-- The fixed rung's ratio of frictional to normal impedance (elliptic cone): with 1 a
         stuck tip creeps under a lateral load (docs/physics.md). -->
    <numeric name="fixed_impratio" data="100"/>
    <!-- The elastic rung (docs/physics.md): an anchored, displacement-driven tissue whose
         surface is a light pad the tip indents. Young's modulus and Poisson's ratio: the
         flex block's below (soft tissues by indentation: about 1-100 kPa). The contact
         follows Sneddon's sphere (Hertz at small indentation), fitted over the force range
         below; beyond it the rung refuses a scenario. -->
    <numeric name="elastic_young" data="50000"/>
    <numeric name="elastic_poisson" data="0.45"/>
    <numeric name="elastic_force_range" data="0.1 5"/>
    <!-- Viscosity in series (a standard linear solid): the pad rides on its anchor through
         a spring-damper that relaxes a held indentation to elastic_relaxation_ratio of its
         first force at the operating force, with time constant elastic_relaxation_time (s).
         Liver relaxes with times spread over 0.01-100 s (Liu and Bilston, Biorheology
         37:191-201, 2000); spleen, kidney, skin and cirrhotic liver to half or less of
         their peak force (Biomech. Model. Mechanobiol. 2020, PMC7595329): 1 s and 0.5. -->
    <numeric name="elastic_relaxation_time" data="1.0"/>
    <numeric name="elastic_relaxation_ratio" data="0.5"/>
    <!-- The force (N) at which the pad's lateral (Mindlin) stiffness 8 G* a is taken. -->
    <numeric name="elastic_operating_force" data="2"/>
    <!-- Tip-tissue friction: the fixed rung's (wet tissue on steel). -->
    <numeric name="elastic_friction" data="0.05"/>
    <!-- The pad: light, so that the tip feels the tissue, not the pad's inertia. -->
    <numeric name="elastic_pad_mass" data="0.005"/>
    <!-- Frictional over normal impedance (elliptic cone): the normal contact is soft (its
         impedance about 1e-4), so friction needs a large ratio to stick (docs/physics.md). -->
    <numeric name="elastic_impratio" data="1e8"/>
    <!-- A deformable block (MuJoCo flexcomp), measured by `vaisdc-mj bench flex`; not yet a
         rung (docs/physics.md). Young's modulus: soft tissues measured by indentation
         mostly lie between about 1 and 100 kPa (review: McKee et al., Tissue Eng. Part B
         17:155-164, 2011); Poisson's ratio: nearly incompressible, as soft tissue is
         usually modelled; density: water's. -->
    <numeric name="flex_young" data="50000"/>
    <numeric name="flex_poisson" data="0.45"/>
    <numeric name="flex_density" data="1000"/>
    <!-- Half-widths along x and y, and the thickness (m). -->
    <numeric name="flex_size" data="0.03 0.02 0.025"/>
    <!-- Mesh: edge length at the contact point (m), and the growth of edges away from it. -->
    <numeric name="flex_finest" data="0.003"/>
    <numeric name="flex_growth" data="1.6"/>

  </custom>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.62 0.72 0.82" rgb2="0.97 0.97 0.97" width="64" height="64"/>
    <texture name="floor_texture" type="2d" builtin="checker" rgb1="0.86 0.86 0.84" rgb2="0.78 0.78 0.76" width="64" height="64"/>
    <material name="floor_material" texture="floor_texture" texrepeat="40 4"/>
    <!-- The tissue is the reward visualisation's "target" (soft_tool.xml: the tool's). -->
    <material name="target" rgba="0.9 0.55 0.55 0.85"/>
    <material name="target_default" rgba="0.9 0.55 0.55 0.85"/>
    <material name="target_highlight" rgba="0.55 0.9 0.6 0.85"/>
  </asset>

  <default>
    <!-- solref and condim are written from the numerics above by the generator, and the
         sliding friction from tissue_friction; torsional and rolling friction stay as here. -->
    <default class="tissue">
      <!-- priority: the contact takes the tissue's solref, solimp and friction, not a mix.
           A small constant impedance (0.002) makes the soft contact a true spring-damper
           on the tissue's mass (README, "Tissue contact"): its regularisation is then
           far larger than the contact's inverse inertia. -->
      <geom type="box" contype="0" conaffinity="1" priority="1" solimp="0.002 0.002 0.001 0.5 2" friction="0 0.005 0.0001" material="target" rgba="0.5 0.5 0.5 1"/>
    </default>
    <!-- The fixed rung's face: a stiff contact (MuJoCo's default impedance, a 4 ms time
         constant: twice the timestep), so that friction sticks and slips as Coulomb's; the
         tissue's K and B sit in the spring joint behind the face (generator). -->
    <default class="tissue_surface">
      <geom type="box" contype="0" conaffinity="1" priority="1" solimp="0.9 0.95 0.001 0.5 2" solref="0.004 1" friction="0 0.005 0.0001" material="target" rgba="0.5 0.5 0.5 1"/>
    </default>
    <!-- The elastic rung's pad: solimp and solref are fitted by the generator. -->
    <default class="tissue_elastic">
      <geom type="box" contype="0" conaffinity="1" priority="1" friction="0 0.005 0.0001" material="target" rgba="0.5 0.5 0.5 1"/>
    </default>
  </default>

  <worldbody>
    <!-- No shadows: with software rendering (llvmpipe) a shadow pass costs 2.4x (41 against 100 fps at 640x480). -->
    <light name="key_light" pos="0.4 -1.2 1.5" dir="-0.3 1 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <light name="fill_light" pos="-0.8 -0.5 1.0" dir="0.8 0.5 -0.6" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.03" size="20 2 0.05" material="floor_material" contype="0" conaffinity="0"/>
    <!-- Fixed views; the tool's own "side" camera follows the base (soft_tool.xml). -->
    <camera name="overview" pos="0 -2.2 0.35" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <camera name="oblique" pos="0.9 -1.0 0.8" xyaxes="0.74 0.67 0 -0.3 0.33 0.9" fovy="40"/>
    <!-- The tissue block slides along the tool axis; its press actuator supplies f(t). It
         rides a frictionless lateral rail (tissue_track) that its frictionless contact never
         pushes, and the generator widens its contact face on the axial rung (README), so the
         force acts along the tool axis wherever the base goes, as in the paper model:
         contact is lost by the tool's motion, never by the scene's size.
         Its height is set by the generator so that the face touches the straight tool's tip. -->
    <body name="tissue" pos="0 0 0.508">
      <joint name="tissue_track" type="slide" axis="1 0 0" limited="false"/>
      <joint name="tissue_slide" type="slide" axis="0 0 1" limited="false"/>
      <!-- Half-width 0.6 m > l: the tip leaves the face sideways only when the tool lies flat. -->
      <geom name="tissue_geom" class="tissue" pos="0 0 0.03" size="0.6 0.08 0.03" mass="0.05"/>
      <site name="tissue_face" pos="0 0 0" size="0.61 0.09 0.01" type="box" rgba="0 0 0 0"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Press: ctrl = f(t) in newtons, pushing the tissue towards the base (-z). -->
    <motor name="tissue_press" joint="tissue_slide" gear="-1" ctrlrange="0 1000"/>
  </actuator>

  <keyframe>
    <!-- Straight tool at the origin, tissue face on the tip: slider, hinge_1, tissue_track,
         tissue_slide. The generator writes one zero per coordinate of the N-segment chain. -->
    <key name="home" qpos="0 0 0 0"/>
  </keyframe>

  <sensor>
    <!-- Normal force of the tip-tissue contact: the controller's measured f. -->
    <touch name="tissue_force" site="tissue_face"/>
  </sensor>
</mujoco>
