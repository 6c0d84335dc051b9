# Transport: DDS participant profiles (and, with the service issue, the server and its store).
add_library(flexinv_service STATIC dds_profile.cpp)
target_include_directories(flexinv_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(flexinv_service PUBLIC flexinv_solvers fastrtps fastcdr PRIVATE flexinv_warnings)
