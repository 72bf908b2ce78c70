// PNG plots through gnuplot (Debian's gnuplot-nox). A plot is described as
// data; render_png writes a gnuplot script with inline data blocks, renders
// to a temporary name and renames, so a failed plot leaves no file behind.
#pragma once
#include <filesystem>
#include <string>
#include <vector>

namespace pirl::io {

struct Series {
  std::string title;
  std::vector<double> x, y, z;  // z only for 3-D plots
  std::string style = "lines";  // gnuplot "with" clause: "lines", "points pt 7 ps 0.8", "linespoints", ...
};

struct PlotSpec {
  std::string title;
  std::string xlabel, ylabel, zlabel;
  bool logx = false, logy = false;
  bool three_d = false;  // splot (x, y, z) series
  int width = 900, height = 600;
  std::vector<Series> series;
};

// The gnuplot script that draws `spec` into the PNG file `output`.
std::string gnuplot_script(const PlotSpec& spec, const std::string& output);

// Whether a gnuplot executable is available.
bool gnuplot_available();

// Renders `spec` to `png`. Returns false (with `why`) when gnuplot is missing
// or fails; plots are a convenience, so callers report and carry on.
bool render_png(const PlotSpec& spec, const std::filesystem::path& png, std::string* why = nullptr);

}  // namespace pirl::io
