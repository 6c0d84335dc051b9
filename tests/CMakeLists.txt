include(GoogleTest)

add_executable(flexinv_tests
  test_beam.cpp test_jacobians.cpp test_simulate.cpp test_rigid.cpp test_paths.cpp
  test_input_errors.cpp test_cli.cpp test_dds_profile.cpp test_dae.cpp test_bvp.cpp
  test_effects.cpp test_optimal.cpp test_multibody.cpp test_spatial_arm.cpp)
target_compile_definitions(flexinv_tests PRIVATE
  FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FLEXINV_BINARY="$<TARGET_FILE:flexinv>")
target_link_libraries(flexinv_tests PRIVATE flexinv_inversion flexinv_identification flexinv_service GTest::gtest_main
                      nlohmann_json::nlohmann_json urdfdom::urdfdom_model)
add_dependencies(flexinv_tests flexinv)
gtest_discover_tests(flexinv_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)

# The diagnosis on recordings of an independent truth simulator (tests/truth/, Debian's python3
# with numpy/scipy): one test per hidden effect, each generating its recording.
add_executable(flexinv_diagnose_tests test_diagnose.cpp)
target_compile_definitions(flexinv_diagnose_tests PRIVATE
  FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FLEXINV_TRUTH_DIR="${CMAKE_BINARY_DIR}/truth")
target_link_libraries(flexinv_diagnose_tests PRIVATE flexinv_identification flexinv_simulation GTest::gtest_main
                      nlohmann_json::nlohmann_json)
gtest_discover_tests(flexinv_diagnose_tests DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 600 LABELS diagnose)
# State estimation (#21) on the same truth recordings and on the lambda robot.
add_executable(flexinv_estimate_tests test_estimate.cpp)
target_compile_definitions(flexinv_estimate_tests PRIVATE
  FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FLEXINV_TRUTH_DIR="${CMAKE_BINARY_DIR}/truth"
  FLEXINV_BINARY="$<TARGET_FILE:flexinv>")
target_link_libraries(flexinv_estimate_tests PRIVATE flexinv_estimation flexinv_inversion
                      GTest::gtest_main)
add_dependencies(flexinv_estimate_tests flexinv)
gtest_discover_tests(flexinv_estimate_tests DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 600 LABELS estimate)
# The estimate's HTML report in a real browser (#21).
add_test(NAME Report.EstimatePageShowsMeasuredEstimatedAndModelSignals
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_estimate.sh $<TARGET_FILE:flexinv>
                 ${CMAKE_BINARY_DIR}/report_estimate_test)
set_tests_properties(Report.EstimatePageShowsMeasuredEstimatedAndModelSignals
                     PROPERTIES TIMEOUT 300 LABELS estimate)
# The HTML report in a real browser (Debian chromium, headless).
add_test(NAME Report.DiagnoseAndValidatePagesLoadInChromiumWithEveryChart
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_diagnose.sh $<TARGET_FILE:flexinv>
                 ${CMAKE_BINARY_DIR}/report_test)
set_tests_properties(Report.DiagnoseAndValidatePagesLoadInChromiumWithEveryChart
                     PROPERTIES TIMEOUT 300 LABELS diagnose)

# Seed 002's rigid-vs-flexible comparison through the joint controllers, drawn and opened in
# headless Chromium (issue #20).
add_test(NAME Report.SawyerCompareFigureLoadsInChromium
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_compare.sh $<TARGET_FILE:flexinv>
                 ${CMAKE_BINARY_DIR}/report_compare_test)
set_tests_properties(Report.SawyerCompareFigureLoadsInChromium PROPERTIES TIMEOUT 300)

# diagnose on a spatial arm: the Sawyer's springs recovered from recordings (issue #20).
add_test(NAME Diagnose.SawyerSpringStiffnessFromARecording
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sawyer_diagnose.sh $<TARGET_FILE:flexinv>
                 ${CMAKE_BINARY_DIR}/sawyer_diagnose_test)
set_tests_properties(Diagnose.SawyerSpringStiffnessFromARecording
                     PROPERTIES TIMEOUT 300 LABELS diagnose)

# Integration tests of the DDS service: real server, client and controller processes on loopback,
# each test on its own domain id (101..).
find_package(HDF5 REQUIRED COMPONENTS C)
pkg_check_modules(MATIO_T REQUIRED IMPORTED_TARGET matio)
pkg_check_modules(SQLITE3_T REQUIRED IMPORTED_TARGET sqlite3)
# Another vendor's DDS (issue #18): a Cyclone DDS client and subscriber in C, its types generated
# from idl/flexinv.idl by Cyclone's idlc (Debian: cyclonedds-dev, cyclonedds-tools).
find_package(CycloneDDS REQUIRED)
idlc_generate(TARGET flexinv_cyclone_types FILES ${PROJECT_SOURCE_DIR}/idl/flexinv.idl
              DEFAULT_EXTENSIBILITY final)
add_executable(flexinv_cyclone_client ${PROJECT_SOURCE_DIR}/clients/examples/cyclone_client.c)
target_link_libraries(flexinv_cyclone_client PRIVATE flexinv_cyclone_types CycloneDDS::ddsc)

add_executable(flexinv_service_tests test_service.cpp test_hostile.cpp test_interop.cpp
               test_multihost.cpp)
target_compile_definitions(flexinv_service_tests PRIVATE
  FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FLEXINV_BINARY="$<TARGET_FILE:flexinv>"
  FLEXINV_CONTROLLER="$<TARGET_FILE:flexinv-controller>"
  FLEXINV_CYCLONE_CLIENT="$<TARGET_FILE:flexinv_cyclone_client>")
target_include_directories(flexinv_service_tests SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(flexinv_service_tests PRIVATE flexinv_service GTest::gtest_main
                      ${HDF5_C_LIBRARIES} PkgConfig::MATIO_T PkgConfig::SQLITE3_T)
add_dependencies(flexinv_service_tests flexinv flexinv-controller flexinv_cyclone_client)
# One at a time (RESOURCE_LOCK): they start servers, kill processes and time progress messages,
# and share the 2 cores with each other badly; the unit tests still run alongside.
gtest_discover_tests(flexinv_service_tests DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 400 LABELS service RESOURCE_LOCK dds)
