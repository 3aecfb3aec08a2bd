// The CPU launcher: runs a per-element body over [0, n) on TBB's worker threads.
#pragma once
#include <cstdint>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

namespace grove::cpu {

template <class Fn>
void for_each_index(int64_t n, Fn&& fn, int64_t grain = 1024) {
    if (n <= 0) return;
    tbb::parallel_for(tbb::blocked_range<int64_t>(0, n, grain), [&](const tbb::blocked_range<int64_t>& r) {
        for (int64_t i = r.begin(); i != r.end(); ++i) fn(i);
    });
}

}  // namespace grove::cpu
