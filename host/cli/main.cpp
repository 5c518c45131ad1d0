// centernet3d: the command-line front end. A thin layer: parse, call the library, report.
#include <cstdio>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "host/cli/commands.h"

namespace {

void print_usage(std::ostream& out) {
  out << "usage: centernet3d COMMAND [options]\n\ncommands:\n";
  for (const auto& command : cn3d::cli::commands())
    out << "  " << command.name << std::string(14 - std::string(command.name).size(), ' ')
        << command.summary << "\n";
  out << "\n`centernet3d COMMAND --help` lists a command's options.\n";
}

}  // namespace

int main(int argc, char** argv) {
  const std::vector<std::string> words(argv + 1, argv + argc);
  if (words.empty() || words[0] == "--help" || words[0] == "-h" || words[0] == "help") {
    print_usage(words.empty() ? std::cerr : std::cout);
    return words.empty() ? 2 : 0;
  }
  for (const auto& command : cn3d::cli::commands()) {
    if (words[0] != command.name) continue;
    const std::vector<std::string> rest(words.begin() + 1, words.end());
    if (!rest.empty() && (rest[0] == "--help" || rest[0] == "-h")) {
      std::cout << "usage: centernet3d " << command.name << " [options]\n"
                << command.summary << "\n\noptions:\n"
                << cn3d::cli::describe_options(command.options);
      return 0;
    }
    try {
      return command.run(cn3d::cli::Args(rest, command.options));
    } catch (const cn3d::cli::UsageError& error) {
      std::cerr << "centernet3d " << command.name << ": " << error.what() << " (see centernet3d "
                << command.name << " --help)\n";
      return 2;
    } catch (const std::exception& error) {
      std::cerr << "centernet3d " << command.name << ": error: " << error.what() << "\n";
      return 1;
    }
  }
  std::cerr << "centernet3d: unknown command '" << words[0] << "'\n\n";
  print_usage(std::cerr);
  return 2;
}
