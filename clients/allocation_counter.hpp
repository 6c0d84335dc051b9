// Counts the heap allocations of one thread: what proves a real-time loop allocation-free (the
// controller's loop, the estimator's step in tests/test_estimate.cpp).
//
// It replaces the global operator new/delete, so include it in exactly ONE translation unit of a
// program. Set g_count_allocs on the thread to watch; g_allocs counts its allocations.
#pragma once

#include <atomic>
#include <cstdlib>
#include <new>

// The replaced global operators pair malloc with free; GCC's -Wmismatched-new-delete cannot see
// that the pair is consistent once they are inlined into callers, so it is silenced here only.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
static thread_local bool g_count_allocs = false;  // counting on this thread
static std::atomic<long> g_allocs{0};
void* operator new(std::size_t n) {
  if (g_count_allocs) g_allocs.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
