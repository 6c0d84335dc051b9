include(GoogleTest)

add_executable(flexinv_tests
  test_beam.cpp test_jacobians.cpp test_simulate.cpp test_rigid.cpp test_paths.cpp
  test_input_errors.cpp test_cli.cpp test_dds_profile.cpp)
target_compile_definitions(flexinv_tests PRIVATE
  FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FLEXINV_BINARY="$<TARGET_FILE:flexinv>")
target_link_libraries(flexinv_tests PRIVATE flexinv_solvers flexinv_service GTest::gtest_main
                      nlohmann_json::nlohmann_json)
add_dependencies(flexinv_tests flexinv)
gtest_discover_tests(flexinv_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
