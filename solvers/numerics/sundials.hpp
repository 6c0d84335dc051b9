// The SUNDIALS objects of one IDAS integration with a dense linear solver, created together and
// freed in every case (also when a callback's exception unwinds through the caller). SUNDIALS
// 6.4 needs a SUNContext for every object; link IDAS, never IDA (both export the same symbols).
//
// Debian 12's SUNDIALS 6.4.1 is built without optimisation (-O0: every loop keeps its indices on
// the stack; its dense LU solve takes 12 500 instructions for 21 unknowns). The integrator's
// vector operations and its dense LU are therefore this project's own, compiled here: the same
// arithmetic in the same order (identical results), 3–10× fewer instructions.
#pragma once

#include <idas/idas.h>
#include <nvector/nvector_serial.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <cstdlib>
#include <string>

namespace flexinv {

/// Replaces the operations of a serial vector (and of every vector later cloned from it) with
/// compiled ones: the same results as SUNDIALS' (see above), also the fused ones it leaves off.
void use_compiled_vector_ops(N_Vector v);
/// A direct linear solver for a dense SUNMatrix: LU with partial pivoting in place, as
/// SUNLinSol_Dense (the same pivots and arithmetic), compiled here.
SUNLinearSolver dense_lu_solver(SUNContext ctx);

class IdaWorkspace {
 public:
  /// n unknowns; `with_id`: also the vector that marks differential (1) and algebraic (0) ones.
  explicit IdaWorkspace(int n, bool with_id = false) {
    SUNContext_Create(nullptr, &ctx_);
    y_ = N_VNew_Serial(n, ctx_);
    yp_ = N_VNew_Serial(n, ctx_);
    if (with_id) id_ = N_VNew_Serial(n, ctx_);
    use_compiled_vector_ops(y_);  // IDAS clones its own vectors from y (and keeps their ops)
    use_compiled_vector_ops(yp_);
    if (id_) use_compiled_vector_ops(id_);
    A_ = SUNDenseMatrix(n, n, ctx_);
    ls_ = dense_lu_solver(ctx_);
    mem_ = IDACreate(ctx_);
  }
  ~IdaWorkspace() {
    IDAFree(&mem_);
    SUNLinSolFree(ls_);
    SUNMatDestroy(A_);
    N_VDestroy(y_);
    N_VDestroy(yp_);
    if (id_) N_VDestroy(id_);
    SUNContext_Free(&ctx_);
  }
  IdaWorkspace(const IdaWorkspace&) = delete;
  IdaWorkspace& operator=(const IdaWorkspace&) = delete;

  void* mem() const { return mem_; }
  N_Vector y() const { return y_; }
  N_Vector yp() const { return yp_; }
  N_Vector id() const { return id_; }
  double* y_data() const { return N_VGetArrayPointer(y_); }
  double* yp_data() const { return N_VGetArrayPointer(yp_); }
  double* id_data() const { return N_VGetArrayPointer(id_); }

  /// IDAInit with the residual, the dense linear solver with the Jacobian, user data, and
  /// SUNDIALS' own error printing off (failures are reported by the caller's result).
  void init(IDAResFn residual, IDALsJacFn jacobian, double t0, void* user_data) {
    IDAInit(mem_, residual, t0, y_, yp_);
    IDASetUserData(mem_, user_data);
    IDASetErrHandlerFn(
        mem_, [](int, const char*, const char*, char*, void*) {}, nullptr);
    IDASetLinearSolver(mem_, ls_, A_);
    IDASetJacFn(mem_, jacobian);
    if (id_) IDASetId(mem_, id_);
  }
  long steps() const {
    long n = 0;
    IDAGetNumSteps(mem_, &n);
    return n;
  }

 private:
  SUNContext ctx_ = nullptr;
  N_Vector y_ = nullptr, yp_ = nullptr, id_ = nullptr;
  SUNMatrix A_ = nullptr;
  SUNLinearSolver ls_ = nullptr;
  void* mem_ = nullptr;
};

/// IDAS's name of a return flag ("IDA_CONV_FAIL", ...).
inline std::string ida_flag_text(int flag) {
  char* name = IDAGetReturnFlagName(flag);
  std::string s = name ? name : "unknown";
  std::free(name);
  return s;
}

}  // namespace flexinv
