#include <iostream>

#include "host/cli/commands.h"
#include "runtime/device.h"

namespace cn3d::cli {

int run_devices(const Args& args) {
  const auto devices = rt::list_devices();
  for (const auto& device : devices) std::cout << rt::describe(device);
  const auto chosen = rt::select_device(devices, rt::device_selector(args.get_or("device", "")));
  std::cout << "selected: " << chosen.summary() << "\n";
  return 0;
}

}  // namespace cn3d::cli
