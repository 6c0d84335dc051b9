# Command-line clients. They call the same library functions as the service.
add_executable(flexinv flexinv_main.cpp commands.cpp compare_command.cpp service_commands.cpp)
target_link_libraries(flexinv PRIVATE flexinv_solvers flexinv_service CLI11::CLI11
                      nlohmann_json::nlohmann_json flexinv_warnings)

# Example real-time client: subscribes to a trajectory and plays it with PD feedback.
add_executable(flexinv-controller controller_main.cpp)
target_link_libraries(flexinv-controller PRIVATE flexinv_service CLI11::CLI11 flexinv_warnings)
