#include "tests/support/cl_environment.h"

#include <gtest/gtest.h>

#include <iostream>
#include <memory>

#include "runtime/device.h"

namespace cn3d::test {
namespace {

std::unique_ptr<rt::Context>& slot() {
  static std::unique_ptr<rt::Context> context;
  return context;
}

class ClEnvironment : public ::testing::Environment {
 public:
  void SetUp() override {
    const auto devices = rt::list_devices();
    auto device = rt::select_device(devices, rt::device_selector(""));
    std::cout << "[ OpenCL   ] platform: " << device.platform_name << " ("
              << device.platform_version << ")\n"
              << "[ OpenCL   ] device:   " << device.summary() << ", driver "
              << device.driver_version << std::endl;
    slot() = std::make_unique<rt::Context>(std::move(device));
  }
  void TearDown() override { slot().reset(); }
};

}  // namespace

rt::Context& context() {
  if (!slot()) throw std::logic_error("the OpenCL test environment is not set up");
  return *slot();
}

}  // namespace cn3d::test

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  ::testing::AddGlobalTestEnvironment(new cn3d::test::ClEnvironment);
  return RUN_ALL_TESTS();
}
