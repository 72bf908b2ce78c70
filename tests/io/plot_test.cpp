#include <filesystem>

#include <gtest/gtest.h>

#include "io/plot.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

io::PlotSpec loss_plot(bool logy) {
  io::PlotSpec p;
  p.title = "loss";
  p.logy = logy;
  p.series = {{"total", {1, 10, 100}, {1e-2, 1e-5, 1e-8}, {}, "lines"}};
  return p;
}

TEST(Plot, LogAxesLabelTheirTicksInExponentNotation) {
  const std::string log = io::gnuplot_script(loss_plot(true), "out.png");
  EXPECT_NE(log.find("set logscale y\nset format y \"%.0e\"\n"), std::string::npos) << log;
  EXPECT_EQ(log.find("set logscale x"), std::string::npos) << log;
  const std::string lin = io::gnuplot_script(loss_plot(false), "out.png");
  EXPECT_EQ(lin.find("set format"), std::string::npos) << lin;
  auto both = loss_plot(true);
  both.logx = true;
  EXPECT_NE(io::gnuplot_script(both, "o.png").find("set logscale x\nset format x \"%g\"\n"), std::string::npos);
}

TEST(Plot, LogPlotRenders) {
  if (!io::gnuplot_available()) GTEST_SKIP() << "gnuplot not installed";
  const auto dir = test::fresh_dir("plot_log");
  std::string why;
  ASSERT_TRUE(io::render_png(loss_plot(true), dir / "loss.png", &why)) << why;
  EXPECT_GT(std::filesystem::file_size(dir / "loss.png"), 1000u);
}

}  // namespace
}  // namespace pirl
