// The `centernet3d` subcommands. Each is a function from its arguments (after the command
// name) to an exit code; errors are thrown and reported by main() as one line on stderr.
#pragma once

#include <string>
#include <vector>

#include "host/cli/args.h"

namespace cn3d::cli {

struct Command {
  const char* name;
  const char* summary;
  std::vector<OptionSpec> options;
  int (*run)(const Args& args);
};

const std::vector<Command>& commands();

int run_devices(const Args& args);
int run_voxelize(const Args& args);
int run_synth(const Args& args);
int run_detect(const Args& args);
int run_bench(const Args& args);
int run_soak(const Args& args);
int run_random_model(const Args& args);
int run_model_info(const Args& args);
int run_eval(const Args& args);

}  // namespace cn3d::cli
