#include "io/plot.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "core/atomic_file.hpp"

namespace pirl::io {

static std::string quoted(const std::string& s) {
  std::string q = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') q += '\\';
    q += c;
  }
  return q + "\"";
}

std::string gnuplot_script(const PlotSpec& spec, const std::string& output) {
  std::ostringstream s;
  s.precision(10);
  for (size_t i = 0; i < spec.series.size(); ++i) {
    const Series& se = spec.series[i];
    s << "$d" << i << " << EOD\n";
    for (size_t j = 0; j < se.x.size(); ++j) {
      double y = j < se.y.size() ? se.y[j] : NAN;
      if (!std::isfinite(se.x[j]) || !std::isfinite(y)) continue;
      s << se.x[j] << " " << y;
      if (spec.three_d) s << " " << (j < se.z.size() ? se.z[j] : NAN);
      s << "\n";
    }
    s << "EOD\n";
  }
  s << "set terminal pngcairo size " << spec.width << "," << spec.height << " noenhanced font 'Sans,10'\n"
    << "set output " << quoted(output) << "\n"
    << "set title " << quoted(spec.title) << "\n"
    << "set xlabel " << quoted(spec.xlabel) << "\nset ylabel " << quoted(spec.ylabel) << "\n"
    << "set grid\nset key outside right top\n";
  // Log axes span decades: their ticks in exponent notation (1e-08, not
  // 0.00000001); %g keeps path counts such as 100 and 1000 as they are.
  if (spec.logx) s << "set logscale x\nset format x \"%g\"\n";
  if (spec.logy) s << "set logscale y\nset format y \"%.0e\"\n";
  if (spec.three_d) s << "set zlabel " << quoted(spec.zlabel) << " rotate parallel\nset view 60,35\nset ticslevel 0\n";
  s << (spec.three_d ? "splot " : "plot ");
  for (size_t i = 0; i < spec.series.size(); ++i) {
    if (i) s << ", \\\n  ";
    s << "$d" << i << (spec.three_d ? " using 1:2:3" : " using 1:2") << " with " << spec.series[i].style
      << " title " << quoted(spec.series[i].title);
  }
  s << "\nunset output\n";
  return s.str();
}

bool gnuplot_available() { return std::system("command -v gnuplot >/dev/null 2>&1") == 0; }

bool render_png(const PlotSpec& spec, const std::filesystem::path& png, std::string* why) {
  if (!gnuplot_available()) {
    if (why) *why = "gnuplot not found (install gnuplot-nox)";
    return false;
  }
  const auto tmp_png = temp_name_for(png);
  const auto script = png.parent_path() / ("." + png.filename().string() + ".gp");
  const std::string text = gnuplot_script(spec, tmp_png.string());
  {
    std::ofstream f(script);
    f << text;
  }
  std::string cmd = "gnuplot " + quoted(script.string()) + " 2>" + quoted(script.string() + ".err");
  int rc = std::system(cmd.c_str());
  std::error_code ec;
  bool ok = rc == 0 && std::filesystem::exists(tmp_png) && std::filesystem::file_size(tmp_png, ec) > 0;
  if (!ok) {
    if (why) {
      std::ifstream e(script.string() + ".err");
      std::stringstream es;
      es << e.rdbuf();
      *why = "gnuplot failed: " + es.str().substr(0, 300);
    }
    std::filesystem::remove(tmp_png, ec);
  } else {
    commit_file(tmp_png, png);
  }
  std::filesystem::remove(script, ec);
  std::filesystem::remove(script.string() + ".err", ec);
  return ok;
}

}  // namespace pirl::io
