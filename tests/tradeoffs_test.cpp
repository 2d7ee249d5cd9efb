// The Pareto front of the tradeoffs table.
#include "ejecta/studies/tradeoffs.hpp"

#include <gtest/gtest.h>

using namespace ejecta;

TEST(MarkPareto, KeepsOnlyUndominatedSettingsPerGroup) {
  auto row = [](std::string group, std::string setting, double err, double time) {
    TradeoffRow r;
    r.group = std::move(group);
    r.setting = std::move(setting);
    r.mean_abs_error = err;
    r.time_ms = time;
    return r;
  };
  std::vector<TradeoffRow> rows{row("a", "fast_bad", 0.10, 1.0), row("a", "slow_good", 0.01, 5.0),
                                row("a", "dominated", 0.10, 2.0), row("a", "tie", 0.01, 5.0),
                                row("b", "only", 0.5, 100.0)};
  TradeoffRow failed;
  failed.group = "a";
  failed.setting = "no_ok_window";
  failed.time_ms = 0.1;
  rows.push_back(failed);
  mark_pareto(rows);
  EXPECT_TRUE(rows[0].pareto);
  EXPECT_TRUE(rows[1].pareto);
  EXPECT_FALSE(rows[2].pareto);
  EXPECT_TRUE(rows[3].pareto);  // equal in both: neither dominates
  EXPECT_TRUE(rows[4].pareto);  // groups are separate
  EXPECT_FALSE(rows[5].pareto);  // no error to compare
}
