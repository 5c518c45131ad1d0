// The OpenCL device every test uses: chosen once per test binary from CN3D_DEVICE (default: the
// first GPU, else the first CPU), created and printed on first use, shared by all tests of the
// binary.
#pragma once

#include "runtime/context.h"

namespace cn3d::test {

// The shared context (profiling off). Throws if there is no OpenCL device.
rt::Context& context();

}  // namespace cn3d::test
