#include "trig/core/stats.h"

#include <algorithm>
#include <cmath>

#include "trig/core/error.h"

namespace trig {

double quantile_of(const at::Tensor& values, double q) {
  const auto v = values.reshape({-1});
  const int64_t n = v.numel();
  TRIG_CHECK(n > 0 && q >= 0 && q <= 1, "", "quantile", "needs values and q in [0, 1], got ", n, " values, q = ", q);
  if (n <= (int64_t{1} << 24)) return at::quantile(v, q).item<double>();
  const double pos = q * static_cast<double>(n - 1);
  const auto lo = static_cast<int64_t>(std::floor(pos));
  const int64_t hi = std::min(lo + 1, n - 1);
  const double a = std::get<0>(at::kthvalue(v, lo + 1)).item<double>();
  const double b = std::get<0>(at::kthvalue(v, hi + 1)).item<double>();
  return a + (pos - static_cast<double>(lo)) * (b - a);
}

}  // namespace trig
