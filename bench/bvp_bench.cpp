// Stable inversion benchmark: flexinv's `bvp` against scipy.integrate.solve_bvp on the same
// boundary value problem (baseline measured in the same run), and a scaling table over the number
// of modes and the output rate.
//
//   flexinv_bvp_bench SCRIPT_DIR     (SCRIPT_DIR holds bvp_scipy.py; run by scripts/bench.sh)
//
// The problem: the TEMSRAD link's tip angle (non-minimum phase), 0.5 rad rest to rest in 1 s,
// 0.5 s pre- and post-actuation. scipy gets the internal dynamics ẋ = A (x − x_r0) + g(t) with A,
// the boundary rows and g sampled at 16 kHz (cubic spline), the same initial mesh and guess, the
// same tolerance and the exact Jacobian A.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

#include "problems/limits.hpp"
#include "problems/model_io.hpp"
#include "problems/request.hpp"
#include "problems/signal.hpp"
#include "solvers/inversion/invert.hpp"
#include "solvers/inversion/method_bvp.hpp"

using namespace flexinv;
using Clock = std::chrono::steady_clock;

namespace {

std::string read(const std::string& f) {
  std::ifstream in(f);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

Request link_request(int modes, double rate) {
  std::string model = read(std::string(FLEXINV_SOURCE_DIR) + "/examples/models/temsrad_arm.yaml");
  const auto p = model.find("modes: 3");
  if (p == std::string::npos) throw std::runtime_error("temsrad_arm.yaml: no 'modes: 3' line");
  model.replace(p, 8, "modes: " + std::to_string(modes));
  std::ostringstream r;
  r << "model:\n";
  std::istringstream lines(model);
  for (std::string l; std::getline(lines, l);) r << "  " << l << "\n";
  r << "method: bvp\noutput: theta_tip\n"
    << "path: {type: rest_to_rest, start: [0.0], end: [0.5], duration: 1.0, order: 9}\n"
    << "pre_actuation: 0.5\npost_actuation: 0.5\nsample_rate: " << rate << "\n"
    << "options: {replay: false}\n";
  return load_request_text(r.str(),
                           std::string(FLEXINV_SOURCE_DIR) + "/examples/requests/bench.yaml");
}

template <class F>
double best_of(int reps, F&& f) {
  double best = 1e300;
  for (int i = 0; i < reps; ++i) {
    auto t0 = Clock::now();
    f();
    best = std::min(best, std::chrono::duration<double>(Clock::now() - t0).count());
  }
  return best;
}

}  // namespace

int main(int argc, char** argv) {
  flexinv::reuse_freed_memory();  // as the CLI and the server's worker processes do
  const std::string script_dir = argc > 1 ? argv[1] : std::string(FLEXINV_SOURCE_DIR) + "/bench";
  // --- side by side with scipy: 3 modes, 1 kHz ------------------------------------------------
  Request req = link_request(3, 1000);
  // The solves alone (scipy, too, is handed the problem set up): the general collocation solver,
  // and what `method: bvp` runs for a linear model, the dichotomy on the output grid.
  double t_setup = best_of(5, [&] { stable_inversion_bvp(req); });
  auto S0 = stable_inversion_bvp(req);
  double t_solve = best_of(5, [&] {
    BvpSolution s = solve_bvp(S0->problem(), S0->mesh, S0->guess, Vec(), S0->options);
    if (!s.ok()) throw std::runtime_error(s.message);
  });
  BvpSolution dich;
  double t_dichotomy = best_of(5, [&] {
    if (!S0->solve_by_dichotomy(dich)) throw std::runtime_error("dichotomy refused");
  });
  InversionResult res;
  double t_invert = best_of(5, [&] { res = invert(req); });
  auto S = stable_inversion_bvp(req);
  BvpSolution sol = solve_bvp(S->problem(), S->mesh, S->guess, Vec(), S->options);
  const std::string dir = (std::filesystem::temp_directory_path() / "flexinv_bvp_bench").string();
  std::filesystem::create_directories(dir);
  {
    nlohmann::json j;
    auto mat = [](const Mat& M) {
      std::vector<std::vector<double>> v(M.rows(), std::vector<double>(M.cols()));
      for (Eigen::Index r = 0; r < M.rows(); ++r)
        for (Eigen::Index c = 0; c < M.cols(); ++c) v[r][c] = M(r, c);
      return v;
    };
    auto vec = [](const Vec& x) { return std::vector<double>(x.data(), x.data() + x.size()); };
    j["A"] = mat(S->A);
    j["Ws"] = mat(S->Ws);
    j["Wu"] = mat(S->Wu);
    j["xr0"] = vec(S->xr0);
    j["xr1"] = vec(S->xr1);
    j["mesh"] = vec(S->mesh);
    j["guess"] = mat(S->guess);
    j["tol"] = S->options.tol;
    j["max_nodes"] = S->options.max_nodes;
    std::ofstream(dir + "/problem.json") << j.dump();
    const int Nf = static_cast<int>(std::llround((S->t1 - S->t0) * 16000)) + 1;
    Mat G(Nf, 1 + S->d), X(res.trajectory.samples(), 1 + S->d);
    for (int k = 0; k < Nf; ++k) {
      const double t = S->t0 + k / 16000.0;
      G(k, 0) = t;
      G.row(k).tail(S->d) = S->forcing(t).transpose();
    }
    for (Eigen::Index k = 0; k < X.rows(); ++k) {
      X(k, 0) = res.trajectory.t[k];
      X.row(k).tail(S->d) = sol.eval(res.trajectory.t[k]).transpose();
    }
    std::vector<std::string> cg{"t"}, cx{"t"};
    for (int j2 = 0; j2 < S->d; ++j2)
      cg.push_back("g" + std::to_string(j2)), cx.push_back("x" + std::to_string(j2));
    write_csv(dir + "/forcing.csv", cg, G);
    write_csv(dir + "/flexinv_solution.csv", cx, X);
  }
  const std::string cmd = "/usr/bin/python3 " + script_dir + "/bvp_scipy.py " + dir;
  FILE* pipe = popen(cmd.c_str(), "r");
  std::string out;
  char buf[4096];
  while (pipe && fgets(buf, sizeof buf, pipe)) out += buf;
  const int rc = pipe ? pclose(pipe) : -1;
  std::printf("stable inversion, TEMSRAD link 3 modes, 2 s at 1 kHz (tol %.0e):\n", S->options.tol);
  double dmax = 0;
  for (Eigen::Index k = 0; k < dich.x.size(); ++k)
    dmax = std::max(dmax, (dich.y.col(k) - sol.eval(dich.x[k])).cwiseAbs().maxCoeff());
  std::printf("  setting up the BVP %8.3f ms  (zero dynamics, boundary rows, forcing map)\n",
              1e3 * t_setup);
  std::printf("  flexinv solve_bvp  %8.3f ms  (collocation, %ld nodes)\n", 1e3 * t_solve,
              static_cast<long>(sol.x.size()));
  std::printf(
      "  flexinv dichotomy  %8.3f ms  (exact on the %ld-sample output grid, what method bvp "
      "runs for a linear model; max |x − x_collocation| %.2e)\n",
      1e3 * t_dichotomy, static_cast<long>(dich.x.size()), dmax);
  std::printf(
      "  flexinv invert     %8.3f ms  (set-up + dichotomy + the grid's algebraic states and "
      "inputs)\n",
      1e3 * t_invert);
  if (rc == 0) {
    nlohmann::json s = nlohmann::json::parse(out);
    const double ts = s["time_s"].get<double>();
    std::printf("  scipy solve_bvp    %8.3f ms  (%d nodes, status %d, max |x − x_flexinv| %.2e)\n",
                1e3 * ts, s["nodes"].get<int>(), s["status"].get<int>(),
                s["max_diff"].get<double>());
    std::printf("  ratio scipy / flexinv: solve_bvp %.1f, dichotomy %.1f, invert %.1f\n",
                ts / t_solve, ts / t_dichotomy, ts / t_invert);
  } else {
    std::printf("  scipy: not run (%s exited %d): %s\n", cmd.c_str(), rc, out.c_str());
  }
  // --- scaling ---------------------------------------------------------------------------------
  std::printf("\nflexinv invert (bvp, no replay) [ms], modes × output rate:\n%6s", "modes");
  const double rates[] = {250, 500, 1000, 2000, 4000};
  for (double r : rates) std::printf(" %9.0f Hz", r);
  std::printf("\n");
  for (int modes = 1; modes <= 8; ++modes) {
    std::printf("%6d", modes);
    for (double r : rates) {
      Request q = link_request(modes, r);
      const double t = best_of(3, [&] { invert(q); });
      std::printf(" %12.2f", 1e3 * t);
    }
    std::printf("\n");
  }
  return 0;
}
