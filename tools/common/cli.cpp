#include "tools/common/cli.h"

#include <c10/util/Exception.h>

#include <iostream>

#include "trig/core/error.h"
#include "trig/core/log.h"

namespace trig::tools {

void add_common_options(CLI::App& app, CommonArgs& args) {
  app.add_option("--threads", args.threads, "Intra-op CPU threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  app.add_option("--device", args.device, "Compute device: cpu, cuda or cuda:N");
  app.add_option("--log-level", args.log_level, "trace, debug, info, warn, error, critical or off");
  app.add_option("--log-file", args.log_file, "Also write the log to this file");
  app.add_flag("--keep-freed-memory", args.keep_freed_memory,
               "Reuse the memory freed tensors leave in the heap instead of returning it to the OS (glibc: "
               "fewer page faults and less system time, higher peak RSS; docs/benchmarks.md)");
}

int run_tool(CLI::App& app, CommonArgs& args, int argc, char** argv, const std::function<int(c10::Device)>& body) {
  const std::string name = app.get_name();
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    init_logging({args.log_level, args.log_file});
    const auto device = init_runtime({args.threads, args.device, args.keep_freed_memory});
    spdlog::debug("{}", runtime_summary());
    return body(device);
  } catch (const Error& e) {
    std::cerr << name << ": error: " << e.what() << "\n";
  } catch (const c10::Error& e) {
    std::cerr << name << ": error: " << e.what_without_backtrace() << "\n";
  } catch (const std::exception& e) {
    std::cerr << name << ": error: " << e.what() << "\n";
  }
  return 1;
}

}  // namespace trig::tools
