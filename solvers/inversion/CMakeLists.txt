# Inversion: the method registry, the shared grid driver, the methods (one method_<name>.cpp
# each) and the comparison of methods. The `optimal` method (Ipopt) will link PkgConfig::IPOPT
# here, and only here.
add_library(flexinv_inversion STATIC
  result.cpp summary_json.cpp method.cpp registry.cpp grid.cpp invert.cpp servo_constraints.cpp
  servo_inverse.cpp method_rigid.cpp method_dae.cpp method_bvp.cpp compare.cpp)
target_link_libraries(flexinv_inversion PUBLIC flexinv_simulation nlohmann_json::nlohmann_json
                      PRIVATE flexinv_warnings)
