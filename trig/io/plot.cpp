#include "trig/io/plot.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string_view>

#include "trig/core/error.h"
#include "trig/io/file.h"

namespace trig::io {
namespace {

const cv::Scalar kBlack(0, 0, 0), kGrid(210, 210, 210), kMinorGrid(235, 235, 235);
constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickScale = 0.45;

int text_width(const std::string& text, double scale) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, 1, &baseline).width;
}

// A grid step of 1, 2 or 5 × 10^k giving about `count` intervals over `range` (> 0).
double nice_step(double range, int count) {
  const double raw = range / count;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  const double r = raw / mag;
  return (r <= 1 ? 1 : r <= 2 ? 2 : r <= 5 ? 5 : 10) * mag;
}

// Tick label for a multiple of `step` on an axis whose largest magnitude is `extent`.
std::string tick_label(double v, double step, double extent) {
  char buf[64];
  if (std::abs(v) < step * 1e-6) v = 0;  // no "-0" or 1e-17 from the multiplication
  if (step >= 1 && extent < 1e7) {
    std::snprintf(buf, sizeof(buf), "%.0f", v);
  } else if (step < 1e-3 || extent >= 1e7) {
    std::snprintf(buf, sizeof(buf), "%.3g", v);
  } else {
    std::snprintf(buf, sizeof(buf), "%.*f", static_cast<int>(-std::floor(std::log10(step) + 1e-9)), v);
  }
  return buf;
}

std::string decade_label(int k) {
  char buf[32];
  if (k >= -3 && k <= 3) {
    std::snprintf(buf, sizeof(buf), "%g", std::pow(10.0, k));
  } else {
    std::snprintf(buf, sizeof(buf), "1e%d", k);
  }
  return buf;
}

struct Range {
  double lo = std::numeric_limits<double>::infinity(), hi = -std::numeric_limits<double>::infinity();
  bool empty() const { return !(lo <= hi); }
  void add(double v) {
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
};

// A linear axis fitted to `r`, widened to whole multiple of a nice step; returns {lo, hi, step}.
std::array<double, 3> linear_axis(Range r, int count) {
  if (r.empty()) r = {0, 1};
  if (r.hi == r.lo) {
    const double pad = r.lo != 0 ? std::abs(r.lo) * 0.1 : 1.0;
    r = {r.lo - pad, r.hi + pad};
  }
  const double step = nice_step(r.hi - r.lo, count);
  return {std::floor(r.lo / step + 1e-9) * step, std::ceil(r.hi / step - 1e-9) * step, step};
}

}  // namespace

std::string format_fixed(double v, int digits) {
  if (!std::isfinite(v)) return "nan";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

int PlotCanvas::px(double x) const {
  return left + static_cast<int>(std::lround((x - x0) / (x1 - x0) * (image.cols - left - right)));
}

int PlotCanvas::py(double y) const {
  return image.rows - bottom - static_cast<int>(std::lround((y - y0) / (y1 - y0) * (image.rows - top - bottom)));
}

void PlotCanvas::x_tick(double x, const std::string& text) {
  cv::line(image, {px(x), py(y0)}, {px(x), py(y1)}, kGrid, 1);
  cv::putText(image, text, {px(x) - 12, py(y0) + 20}, kFont, kTickScale, kBlack, 1, cv::LINE_AA);
}

void PlotCanvas::y_tick(double y, const std::string& text) {
  cv::line(image, {px(x0), py(y)}, {px(x1), py(y)}, kGrid, 1);
  cv::putText(image, text, {8, py(y) + 5}, kFont, kTickScale, kBlack, 1, cv::LINE_AA);
}

void PlotCanvas::frame(const std::string& title, const std::string& x_label, const std::string& y_label) {
  cv::line(image, {px(x0), py(y0)}, {px(x1), py(y0)}, kBlack, 1);
  cv::line(image, {px(x0), py(y0)}, {px(x0), py(y1)}, kBlack, 1);
  cv::putText(image, title, {left, 25}, kFont, 0.6, kBlack, 1, cv::LINE_AA);
  cv::putText(image, x_label, {image.cols / 2 - 60, image.rows - 15}, kFont, 0.5, kBlack, 1, cv::LINE_AA);
  cv::putText(image, y_label, {left + 5, top + 15}, kFont, 0.5, kBlack, 1, cv::LINE_AA);
}

void PlotCanvas::axes(const std::string& title, const std::string& x_label, const std::string& y_label, int xticks,
                      int yticks) {
  for (int i = 0; i <= xticks; ++i) {
    const double x = x0 + (x1 - x0) * i / xticks;
    x_tick(x, format_fixed(x, x1 - x0 >= xticks ? 0 : 2));
  }
  for (int i = 0; i <= yticks; ++i) {
    const double y = y0 + (y1 - y0) * i / yticks;
    y_tick(y, format_fixed(y, y1 - y0 >= yticks ? 0 : 2));
  }
  frame(title, x_label, y_label);
}

void write_png(const std::filesystem::path& file, const cv::Mat& image) {
  std::vector<uchar> bytes;
  TRIG_CHECK(cv::imencode(".png", image, bytes), file.string(), "", "PNG encoding failed");
  write_file_atomic(file, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

void plot_curves(const std::filesystem::path& file, const std::vector<PlotSeries>& series, const std::string& title,
                 const std::string& x_label, const std::string& y_label, bool log_y) {
  // The points that are drawn, in data coordinates of the canvas (log10 y with log_y).
  std::vector<std::vector<cv::Point2d>> points(series.size());
  Range xr, yr;
  for (size_t s = 0; s < series.size(); ++s) {
    const auto& ser = series[s];
    TRIG_CHECK(ser.xs.size() == ser.ys.size(), file.string(), "series '" + ser.name + "'", ser.xs.size(),
               " x values but ", ser.ys.size(), " y values");
    for (size_t i = 0; i < ser.xs.size(); ++i) {
      const double x = ser.xs[i];
      double y = ser.ys[i];
      if (!std::isfinite(x) || !std::isfinite(y) || (log_y && y <= 0)) continue;
      if (log_y) y = std::log10(y);
      points[s].push_back({x, y});
      xr.add(x);
      yr.add(y);
    }
  }

  PlotCanvas c;
  const auto [xlo, xhi, xstep] = linear_axis(xr, 6);
  c.x0 = xlo;
  c.x1 = xhi;
  const double xextent = std::max(std::abs(xlo), std::abs(xhi));
  // Tick values and labels first: the left margin has to fit the widest y label.
  std::vector<std::pair<double, std::string>> yticks;
  std::vector<double> minor;
  if (log_y) {
    int lo = yr.empty() ? 0 : static_cast<int>(std::floor(yr.lo + 1e-12));
    int hi = yr.empty() ? 1 : static_cast<int>(std::ceil(yr.hi - 1e-12));
    if (hi <= lo) hi = lo + 1;
    c.y0 = lo;
    c.y1 = hi;
    const int every = std::max(1, (hi - lo + 7) / 8);
    for (int k = lo; k <= hi; k += every) yticks.emplace_back(k, decade_label(k));
    if (hi - lo <= 4)
      for (int k = lo; k < hi; ++k)
        for (int m = 2; m <= 9; ++m) minor.push_back(k + std::log10(static_cast<double>(m)));
  } else {
    const auto [ylo, yhi, ystep] = linear_axis(yr, 5);
    c.y0 = ylo;
    c.y1 = yhi;
    const double yextent = std::max(std::abs(ylo), std::abs(yhi));
    for (double k = std::round(ylo / ystep); k * ystep <= yhi + ystep * 1e-6; k += 1)
      yticks.emplace_back(k * ystep, tick_label(k * ystep, ystep, yextent));
  }
  int widest = 0;
  for (const auto& t : yticks) widest = std::max(widest, text_width(t.second, kTickScale));
  c.left = std::max(c.left, widest + 16);
  // The last x label is centred on the right edge of the plot area: keep it inside the image.
  c.right = std::max(c.right, text_width(tick_label(xhi, xstep, xextent), kTickScale) / 2 + 6);

  for (double m : minor) cv::line(c.image, {c.px(c.x0), c.py(m)}, {c.px(c.x1), c.py(m)}, kMinorGrid, 1);
  for (double k = std::round(xlo / xstep); k * xstep <= xhi + xstep * 1e-6; k += 1) {
    const double x = k * xstep;
    const auto text = tick_label(x, xstep, xextent);
    // Centred under the grid line (x_tick's fixed offset suits only the short labels of the reports).
    cv::line(c.image, {c.px(x), c.py(c.y0)}, {c.px(x), c.py(c.y1)}, kGrid, 1);
    cv::putText(c.image, text, {c.px(x) - text_width(text, kTickScale) / 2, c.py(c.y0) + 20}, kFont, kTickScale,
                kBlack, 1, cv::LINE_AA);
  }
  for (const auto& [y, text] : yticks) c.y_tick(y, text);
  c.frame(title, x_label, log_y ? y_label + " (log scale)" : y_label);

  for (size_t s = 0; s < series.size(); ++s) {
    const auto colour = kPlotColours[s % kPlotColours.size()];
    const auto& p = points[s];
    auto pixel = [&](const cv::Point2d& q) { return cv::Point(c.px(q.x), c.py(q.y)); };
    for (size_t i = 1; i < p.size(); ++i) cv::line(c.image, pixel(p[i - 1]), pixel(p[i]), colour, 2, cv::LINE_AA);
    // Markers while they stay readable, so that a single point or a sparse series is visible.
    if (p.size() <= 50)
      for (const auto& q : p) cv::circle(c.image, pixel(q), 3, colour, cv::FILLED, cv::LINE_AA);
  }

  // Legend: a framed white box in the top-right corner of the plot area.
  if (!series.empty()) {
    std::vector<std::string> names;
    int width = 0;
    for (size_t s = 0; s < series.size(); ++s) {
      names.push_back(points[s].empty() ? series[s].name + " (no data)" : series[s].name);
      width = std::max(width, text_width(names.back(), kTickScale));
    }
    const int row = 18, box_w = width + 48, box_h = row * static_cast<int>(names.size()) + 8;
    const cv::Point corner(c.image.cols - c.right - 8 - box_w, c.top + 8);
    cv::rectangle(c.image, corner, corner + cv::Point(box_w, box_h), cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(c.image, corner, corner + cv::Point(box_w, box_h), cv::Scalar(150, 150, 150), 1);
    for (size_t s = 0; s < names.size(); ++s) {
      const int y = corner.y + 13 + row * static_cast<int>(s);
      const auto colour = kPlotColours[s % kPlotColours.size()];
      cv::line(c.image, {corner.x + 8, y}, {corner.x + 36, y}, colour, 2, cv::LINE_AA);
      cv::putText(c.image, names[s], {corner.x + 42, y + 5}, kFont, kTickScale, kBlack, 1, cv::LINE_AA);
    }
  }
  write_png(file, c.image);
}

}  // namespace trig::io
