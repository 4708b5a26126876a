// keepLargeAllocationsResident(): mallopt(M_MMAP_MAX, 0) and mallopt(M_TRIM_THRESHOLD, INT_MAX), so
// freed tensor memory stays in the process and large activations are not page-faulted in again on
// every inference (~3.4 ms/MiB on the reference VM). It changes the whole process, so only a
// program's main() calls it (the tools), before any large allocation; the live graph's manager
// gets the same from the environment (MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295, set by
// transfusion_pose.launch), and so do the tests (CMakeLists.txt, scripts/test.sh).
#pragma once

#include <malloc.h>

#include <climits>

namespace transfusion_pose {

inline void keepLargeAllocationsResident() {
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, INT_MAX);
}

}  // namespace transfusion_pose
