#pragma once
// Small PNG plots drawn with OpenCV, for reports and training curves: a canvas with a plot area inside
// margins (data coordinates -> pixels, grid, tick labels, axis titles), a colour palette, an atomic PNG
// writer, and line plots of named series with a legend and an optional log10 y axis.
// Images are 8-bit BGR (OpenCV's order).

#include <opencv2/core.hpp>

#include <array>
#include <filesystem>
#include <string>
#include <vector>

namespace trig::io {

// Line colours (BGR), used in order and cycled: kPlotColours[i % kPlotColours.size()].
inline const std::array<cv::Scalar, 6> kPlotColours = {
    cv::Scalar(200, 80, 30), cv::Scalar(40, 40, 220), cv::Scalar(40, 160, 40),
    cv::Scalar(160, 40, 160), cv::Scalar(20, 140, 220), cv::Scalar(90, 90, 90)};

// `v` with `digits` decimals ("%.*f"); "nan" for a non-finite value.
std::string format_fixed(double v, int digits);

// A white canvas; the plot area is the image less the margins and maps [x0,x1] × [y0,y1] (y up).
struct PlotCanvas {
  cv::Mat image{480, 640, CV_8UC3, cv::Scalar(255, 255, 255)};
  int left = 70, right = 20, top = 40, bottom = 60;
  double x0 = 0, x1 = 1, y0 = 0, y1 = 1;

  // Pixel column / row of a data coordinate (needs x1 != x0, y1 != y0).
  int px(double x) const;
  int py(double y) const;
  // A vertical (x_tick) or horizontal (y_tick) grid line at a data coordinate, labelled below / left.
  void x_tick(double x, const std::string& text);
  void y_tick(double y, const std::string& text);
  // The x and y axis lines, the title above the plot area and the two axis titles.
  void frame(const std::string& title, const std::string& x_label, const std::string& y_label);
  // Evenly spaced ticks (xticks + 1 and yticks + 1 of them, labelled with 0 or 2 decimals), then frame().
  void axes(const std::string& title, const std::string& x_label, const std::string& y_label, int xticks, int yticks);
};

// Encodes `image` as PNG and writes it atomically (trig::Error naming the file on failure).
void write_png(const std::filesystem::path& file, const cv::Mat& image);

// One named curve; xs and ys have the same length.
struct PlotSeries {
  std::string name;
  std::vector<double> xs, ys;
};

// A 640×480 line plot of every series (colours from kPlotColours, a legend in the top-right corner),
// axes fitted to the data. Points with a non-finite x or y (and, with log_y, y <= 0) are skipped: the
// line joins the neighbouring points that are drawn. log_y plots log10(y) with a tick at each power of
// ten (every n-th one beyond 8 decades) and appends " (log scale)" to the y label. Series of different
// lengths for x and y are a trig::Error naming the file and the series.
void plot_curves(const std::filesystem::path& file, const std::vector<PlotSeries>& series, const std::string& title,
                 const std::string& x_label, const std::string& y_label, bool log_y);

}  // namespace trig::io
