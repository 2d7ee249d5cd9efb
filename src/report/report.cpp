// `ejecta report DIR`: which page a folder gets, from what the tools wrote there.
#include "ejecta/report/report.hpp"

#include "ejecta/core/error.hpp"

namespace ejecta {

namespace fs = std::filesystem;

ReportSummary write_report(const fs::path& dir, const BatchReportOptions& options) {
  if (fs::exists(dir / "results.json")) return write_shot_report(dir, options.shot);
  if (fs::exists(dir / "summary.json")) return write_batch_report(dir, options);
  if (fs::exists(dir / "curtain.json")) return write_simulation_report(dir, options.shot);
  throw InputError(dir.string() +
                   ": no results.json (analyse), summary.json (batch) or curtain.json "
                   "(simulate, particles) to report on");
}

}  // namespace ejecta
