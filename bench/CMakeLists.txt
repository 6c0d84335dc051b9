# Benchmarks: numbers and ratios against baselines measured in the same run (never timed
# assertions in the test suite). Run with scripts/bench.sh.
add_executable(flexinv_bench bench_models.cpp)
target_compile_definitions(flexinv_bench PRIVATE FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(flexinv_bench PRIVATE flexinv_inversion flexinv_estimation benchmark::benchmark)

# Service benchmark: spawns real servers (flexinv serve) on loopback domains 120..125.
add_executable(flexinv_service_bench service_bench.cpp)
target_compile_definitions(flexinv_service_bench PRIVATE FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(flexinv_service_bench PRIVATE flexinv_service)

# Stable inversion vs scipy.integrate.solve_bvp (Debian python3-scipy), and its scaling.
add_executable(flexinv_bvp_bench bvp_bench.cpp)
target_compile_definitions(flexinv_bvp_bench PRIVATE FLEXINV_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(flexinv_bvp_bench PRIVATE flexinv_inversion nlohmann_json::nlohmann_json)
