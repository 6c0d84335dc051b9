#include "solvers/numerics/sundials.hpp"

#include <cmath>
#include <new>
#include <vector>

namespace flexinv {

namespace {

// --- Vector operations (serial vectors), the same arithmetic in the same order as SUNDIALS'
// own: only the compiler's optimisation differs. ---

struct Span {
  double* d;
  sunindextype n;
};
Span span(N_Vector v) { return {NV_DATA_S(v), NV_LENGTH_S(v)}; }

void linear_sum(double a, N_Vector x, double b, N_Vector y, N_Vector z) {
  const double *xd = NV_DATA_S(x), *yd = NV_DATA_S(y);
  auto [zd, n] = span(z);
  if (a == b && std::abs(a) != 1.0) {  // a (x + y), as SUNDIALS rounds it
    for (sunindextype i = 0; i < n; ++i) zd[i] = a * (xd[i] + yd[i]);
  } else if (a == -b && std::abs(a) != 1.0) {  // a (x − y)
    for (sunindextype i = 0; i < n; ++i) zd[i] = a * (xd[i] - yd[i]);
  } else {  // every other case of SUNDIALS' rounds alike (multiplications by ±1 are exact)
    for (sunindextype i = 0; i < n; ++i) zd[i] = a * xd[i] + b * yd[i];
  }
}
void constant(double c, N_Vector z) {
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = c;
}
void prod(N_Vector x, N_Vector y, N_Vector z) {
  const double *xd = NV_DATA_S(x), *yd = NV_DATA_S(y);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = xd[i] * yd[i];
}
void div(N_Vector x, N_Vector y, N_Vector z) {
  const double *xd = NV_DATA_S(x), *yd = NV_DATA_S(y);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = xd[i] / yd[i];
}
void scale(double c, N_Vector x, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = c * xd[i];
}
void abs_(N_Vector x, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = std::abs(xd[i]);
}
void inv(N_Vector x, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = 1.0 / xd[i];
}
void add_const(N_Vector x, double b, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = xd[i] + b;
}
double dot(N_Vector x, N_Vector y) {
  const double *xd = NV_DATA_S(x), *yd = NV_DATA_S(y);
  const sunindextype n = NV_LENGTH_S(x);
  double s = 0.0;
  for (sunindextype i = 0; i < n; ++i) s += xd[i] * yd[i];
  return s;
}
double max_norm(N_Vector x) {
  auto [xd, n] = span(x);
  double m = 0.0;
  for (sunindextype i = 0; i < n; ++i) m = std::abs(xd[i]) > m ? std::abs(xd[i]) : m;
  return m;
}
double wrms_norm(N_Vector x, N_Vector w) {
  const double* wd = NV_DATA_S(w);
  auto [xd, n] = span(x);
  double s = 0.0;
  for (sunindextype i = 0; i < n; ++i) {
    const double p = xd[i] * wd[i];
    s += p * p;
  }
  return std::sqrt(s / static_cast<double>(n));
}
double wrms_norm_mask(N_Vector x, N_Vector w, N_Vector id) {
  const double *wd = NV_DATA_S(w), *idd = NV_DATA_S(id);
  auto [xd, n] = span(x);
  double s = 0.0;
  for (sunindextype i = 0; i < n; ++i)
    if (idd[i] > 0.0) {
      const double p = xd[i] * wd[i];
      s += p * p;
    }
  return std::sqrt(s / static_cast<double>(n));
}
double min_(N_Vector x) {
  auto [xd, n] = span(x);
  double m = xd[0];
  for (sunindextype i = 1; i < n; ++i) m = xd[i] < m ? xd[i] : m;
  return m;
}
void compare(double c, N_Vector x, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  for (sunindextype i = 0; i < n; ++i) zd[i] = std::abs(xd[i]) >= c ? 1.0 : 0.0;
}
sunbooleantype inv_test(N_Vector x, N_Vector z) {
  const double* xd = NV_DATA_S(x);
  auto [zd, n] = span(z);
  bool ok = true;
  for (sunindextype i = 0; i < n; ++i) {
    if (xd[i] == 0.0)
      ok = false;
    else
      zd[i] = 1.0 / xd[i];
  }
  return ok ? SUNTRUE : SUNFALSE;
}
// z = Σ c_i X_i (z may be X_0), summed left to right as SUNDIALS' fallback does.
int linear_combination(int nv, double* c, N_Vector* X, N_Vector z) {
  auto [zd, n] = span(z);
  double* xs[64];
  if (nv > 64) return -1;
  for (int k = 0; k < nv; ++k) xs[k] = NV_DATA_S(X[k]);
  for (sunindextype i = 0; i < n; ++i) {
    double s = c[0] * xs[0][i];
    for (int k = 1; k < nv; ++k) s = c[k] * xs[k][i] + s;
    zd[i] = s;
  }
  return 0;
}
// Z_k = a_k x + Y_k.
int scale_add_multi(int nv, double* a, N_Vector x, N_Vector* Y, N_Vector* Z) {
  auto [xd, n] = span(x);
  for (int k = 0; k < nv; ++k) {
    const double *yd = NV_DATA_S(Y[k]), ak = a[k];
    double* zd = NV_DATA_S(Z[k]);
    for (sunindextype i = 0; i < n; ++i) zd[i] = ak * xd[i] + yd[i];
  }
  return 0;
}
int dot_prod_multi(int nv, N_Vector x, N_Vector* Y, double* d) {
  for (int k = 0; k < nv; ++k) d[k] = dot(x, Y[k]);
  return 0;
}

// --- Dense LU with partial pivoting in place of the matrix, column by column: SUNDIALS'
// denseGETRF/denseGETRS (the same pivots and operations). ---

struct DenseLu {
  std::vector<sunindextype> pivots;
  sunindextype last_flag = 0;
};
DenseLu& lu_of(SUNLinearSolver S) { return *static_cast<DenseLu*>(S->content); }

int lu_setup(SUNLinearSolver S, SUNMatrix A) {
  DenseLu& c = lu_of(S);
  const sunindextype n = SUNDenseMatrix_Columns(A);
  double* a = SUNDenseMatrix_Data(A);
  c.pivots.resize(static_cast<size_t>(n));
  for (sunindextype k = 0; k < n; ++k) {
    double* ck = a + k * n;
    sunindextype p = k;
    for (sunindextype i = k + 1; i < n; ++i)
      if (std::abs(ck[i]) > std::abs(ck[p])) p = i;
    c.pivots[static_cast<size_t>(k)] = p;
    if (ck[p] == 0.0) {
      c.last_flag = k + 1;
      return SUNLS_LUFACT_FAIL;  // singular: recoverable (IDAS retries with a smaller step)
    }
    if (p != k)
      for (sunindextype j = 0; j < n; ++j) std::swap(a[j * n + k], a[j * n + p]);
    const double mult = 1.0 / ck[k];
    for (sunindextype i = k + 1; i < n; ++i) ck[i] *= mult;
    for (sunindextype j = k + 1; j < n; ++j) {
      double* cj = a + j * n;
      const double akj = cj[k];
      if (akj != 0.0)
        for (sunindextype i = k + 1; i < n; ++i) cj[i] -= akj * ck[i];
    }
  }
  c.last_flag = 0;
  return SUNLS_SUCCESS;
}

int lu_solve(SUNLinearSolver S, SUNMatrix A, N_Vector x, N_Vector b, double) {
  const DenseLu& c = lu_of(S);
  const sunindextype n = SUNDenseMatrix_Columns(A);
  const double* a = SUNDenseMatrix_Data(A);
  double* xd = NV_DATA_S(x);
  if (x != b) {
    const double* bd = NV_DATA_S(b);
    for (sunindextype i = 0; i < n; ++i) xd[i] = bd[i];
  }
  for (sunindextype k = 0; k < n; ++k) {
    const sunindextype p = c.pivots[static_cast<size_t>(k)];
    if (p != k) std::swap(xd[k], xd[p]);
  }
  for (sunindextype k = 0; k < n - 1; ++k) {
    const double* ck = a + k * n;
    const double bk = xd[k];
    for (sunindextype i = k + 1; i < n; ++i) xd[i] -= ck[i] * bk;
  }
  for (sunindextype k = n - 1; k > 0; --k) {
    const double* ck = a + k * n;
    xd[k] /= ck[k];
    const double bk = -xd[k];
    for (sunindextype i = 0; i < k; ++i) xd[i] += bk * ck[i];
  }
  xd[0] /= a[0];
  return SUNLS_SUCCESS;
}

}  // namespace

void use_compiled_vector_ops(N_Vector v) {
  N_Vector_Ops o = v->ops;
  o->nvlinearsum = linear_sum;
  o->nvconst = constant;
  o->nvprod = prod;
  o->nvdiv = div;
  o->nvscale = scale;
  o->nvabs = abs_;
  o->nvinv = inv;
  o->nvaddconst = add_const;
  o->nvdotprod = dot;
  o->nvmaxnorm = max_norm;
  o->nvwrmsnorm = wrms_norm;
  o->nvwrmsnormmask = wrms_norm_mask;
  o->nvmin = min_;
  o->nvcompare = compare;
  o->nvinvtest = inv_test;
  o->nvlinearcombination = linear_combination;
  o->nvscaleaddmulti = scale_add_multi;
  o->nvdotprodmulti = dot_prod_multi;
}

SUNLinearSolver dense_lu_solver(SUNContext ctx) {
  SUNLinearSolver S = SUNLinSolNewEmpty(ctx);
  if (!S) throw std::bad_alloc();
  S->content = new DenseLu;
  S->ops->gettype = [](SUNLinearSolver) { return SUNLINEARSOLVER_DIRECT; };
  S->ops->getid = [](SUNLinearSolver) { return SUNLINEARSOLVER_CUSTOM; };
  S->ops->initialize = [](SUNLinearSolver) { return SUNLS_SUCCESS; };
  S->ops->setup = lu_setup;
  S->ops->solve = lu_solve;
  S->ops->lastflag = [](SUNLinearSolver s) { return lu_of(s).last_flag; };
  S->ops->free = [](SUNLinearSolver s) {
    if (!s) return SUNLS_SUCCESS;
    delete static_cast<DenseLu*>(s->content);
    s->content = nullptr;
    SUNLinSolFreeEmpty(s);
    return SUNLS_SUCCESS;
  };
  return S;
}

}  // namespace flexinv
