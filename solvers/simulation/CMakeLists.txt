# Forward simulation of a model (IDAS) and the replay that proves every inversion.
add_library(flexinv_simulation STATIC simulate.cpp replay.cpp)
target_link_libraries(flexinv_simulation PUBLIC flexinv_problems flexinv_numerics
                      PRIVATE flexinv_warnings)
