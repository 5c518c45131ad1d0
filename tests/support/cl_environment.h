// The OpenCL device every test uses: chosen once per test binary from CN3D_DEVICE (default: the
// first GPU, else the first CPU), printed at start-up, shared by all tests of the binary.
#pragma once

#include "runtime/context.h"

namespace cn3d::test {

// The shared context (profiling off). Fails the test binary at start-up if there is no device.
rt::Context& context();

}  // namespace cn3d::test
