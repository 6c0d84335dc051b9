// Real processes for the integration tests: spawn the flexinv executables, wait with a timeout,
// kill them. Output goes to a log file the test can read.
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace flexinv::test {

class Process {
 public:
  Process() = default;
  Process(const std::vector<std::string>& argv, const std::string& log) : log_(log) {
    // Truncate here, not in the child: a reader must never see a previous run's log.
    std::ofstream(log, std::ios::trunc).close();
    pid_ = fork();
    if (pid_ == 0) {
      // If the test process dies (a crash, an abort) its servers must not outlive it: they would
      // keep running on the test's domain. (Processes are spawned from the main thread; the
      // signal follows the death of the spawning thread.)
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      dup2(fd, 1);
      dup2(fd, 2);
      std::vector<char*> a;
      for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
      a.push_back(nullptr);
      execv(a[0], a.data());
      _exit(127);
    }
  }
  Process(Process&& o) noexcept { *this = std::move(o); }
  Process& operator=(Process&& o) noexcept {
    std::swap(pid_, o.pid_);
    std::swap(log_, o.log_);
    std::swap(code_, o.code_);
    return *this;
  }
  ~Process() {
    if (pid_ > 0 && code_ == kRunning) {
      ::kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  pid_t pid() const { return pid_; }
  void kill(int sig) { ::kill(pid_, sig); }
  /// Exit code, 128 + signal if killed, or −1 if still running after timeout_s.
  int wait(double timeout_s) {
    if (code_ != kRunning) return code_;
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      int st = 0;
      rusage ru{};
      pid_t r = wait4(pid_, &st, WNOHANG, &ru);
      if (r == pid_) {
        code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
        peak_rss_mb_ = static_cast<double>(ru.ru_maxrss) / 1024.0;
        return code_;
      }
      if (std::chrono::steady_clock::now() > until) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
  }
  bool alive() { return wait(0) == -1; }
  /// Peak resident memory of the finished process (its largest child's, if larger) [MiB].
  double peak_rss_mb() const { return peak_rss_mb_; }
  /// Resident memory now (of the running process) [MiB], from /proc.
  double rss_mb() const {
    std::ifstream in("/proc/" + std::to_string(pid_) + "/statm");
    double size = 0, resident = 0;
    in >> size >> resident;
    return resident * static_cast<double>(sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
  }
  std::string output() const {
    std::ifstream in(log_);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  /// Waits until the log contains `text`.
  bool wait_for_output(const std::string& text, double timeout_s) {
    const auto until = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < until) {
      if (output().find(text) != std::string::npos) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

 private:
  static constexpr int kRunning = -1000;
  pid_t pid_ = -1;
  std::string log_;
  int code_ = kRunning;
  double peak_rss_mb_ = 0;
};

}  // namespace flexinv::test
