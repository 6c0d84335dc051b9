# Numerics, one library per concern, each depending only on the ones listed before it
# (docs/architecture.md): numerics (no model) <- simulation <- inversion, identification
# <- estimation.
# A solver talks to a model only through problems/model.hpp.
add_subdirectory(numerics)
add_subdirectory(simulation)
add_subdirectory(inversion)
add_subdirectory(identification)
add_subdirectory(estimation)
