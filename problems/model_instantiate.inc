// Explicit instantiation of a model's residual_t and outputs_t for every scalar of
// FLEXINV_RESIDUAL_SCALARS / FLEXINV_OUTPUT_SCALARS (problems/model.hpp), and of its
// residual_along_t for FLEXINV_ALONG_SCALARS if it defines FLEXINV_MODEL_HAS_ALONG. Include at
// the end of the model's .cpp, inside namespace flexinv, after  #define FLEXINV_MODEL_CLASS Name.
#define FLEXINV_INSTANTIATE_RESIDUAL(S)                                                            \
  template void FLEXINV_MODEL_CLASS::residual_t<S>(double, const S*, const S*, const S*, const S*, \
                                                   S*) const;
#define FLEXINV_INSTANTIATE_OUTPUTS(S) \
  template void FLEXINV_MODEL_CLASS::outputs_t<S>(const S*, const S*, const S*, S*) const;
FLEXINV_RESIDUAL_SCALARS(FLEXINV_INSTANTIATE_RESIDUAL)
FLEXINV_OUTPUT_SCALARS(FLEXINV_INSTANTIATE_OUTPUTS)
#ifdef FLEXINV_MODEL_HAS_ALONG  // the model's own residual_along_t
// ModelT falls back to residual_t silently if it cannot call it (e.g. private): fail here instead.
static_assert(
    requires(const FLEXINV_MODEL_CLASS& m, const Taylor2* x, Taylor2* r) {
      m.residual_along_t(0.0, x, x, x, x, r);
    },
    "residual_along_t is not callable by ModelT");
#define FLEXINV_INSTANTIATE_ALONG(S)                                                           \
  template void FLEXINV_MODEL_CLASS::residual_along_t<S>(double, const S*, const S*, const S*, \
                                                         const S*, S*) const;
FLEXINV_ALONG_SCALARS(FLEXINV_INSTANTIATE_ALONG)
#undef FLEXINV_INSTANTIATE_ALONG
#undef FLEXINV_MODEL_HAS_ALONG
#endif
#undef FLEXINV_INSTANTIATE_RESIDUAL
#undef FLEXINV_INSTANTIATE_OUTPUTS
#undef FLEXINV_MODEL_CLASS
