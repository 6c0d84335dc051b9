# Physics: models, effects (one component per file in effects/), paths, file formats. Knows
# nothing about solvers.
add_library(flexinv_problems STATIC
  limits.cpp yaml_field.cpp beam_fe.cpp model.cpp flexible_link.cpp spring_chain.cpp serial_arm.cpp
  serial_arm_parameters.cpp multibody.cpp multibody_parameters.cpp spatial_arm.cpp urdf_io.cpp model_io.cpp path.cpp signal.cpp modes.cpp request.cpp
  effects/effect_model.cpp effects/registry.cpp effects/friction.cpp effects/motor_electrical.cpp
  effects/extra_mode.cpp effects/stiffness.cpp effects/sensor_offset.cpp effects/backlash.cpp
  effects/input_signal.cpp effects/joint_pd.cpp)
target_include_directories(flexinv_problems PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(flexinv_problems PUBLIC Eigen3::Eigen yaml-cpp PRIVATE urdfdom::urdfdom_model
                      flexinv_warnings)
