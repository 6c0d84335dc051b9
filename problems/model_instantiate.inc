// Explicit instantiation of a model's residual_t and outputs_t for every scalar of
// FLEXINV_RESIDUAL_SCALARS / FLEXINV_OUTPUT_SCALARS (problems/model.hpp). Include at the end of the
// model's .cpp, inside namespace flexinv, after  #define FLEXINV_MODEL_CLASS Name.
#define FLEXINV_INSTANTIATE_RESIDUAL(S) \
  template void FLEXINV_MODEL_CLASS::residual_t<S>(double, const S*, const S*, const S*, const S*, S*) const;
#define FLEXINV_INSTANTIATE_OUTPUTS(S) \
  template void FLEXINV_MODEL_CLASS::outputs_t<S>(const S*, const S*, const S*, S*) const;
FLEXINV_RESIDUAL_SCALARS(FLEXINV_INSTANTIATE_RESIDUAL)
FLEXINV_OUTPUT_SCALARS(FLEXINV_INSTANTIATE_OUTPUTS)
#undef FLEXINV_INSTANTIATE_RESIDUAL
#undef FLEXINV_INSTANTIATE_OUTPUTS
#undef FLEXINV_MODEL_CLASS
