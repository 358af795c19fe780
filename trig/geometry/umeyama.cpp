#include "trig/geometry/umeyama.h"

#include <cmath>

#include "trig/core/error.h"
#include "trig/geometry/transform.h"

namespace trig::geometry {

at::Tensor Sim3::apply(const at::Tensor& points) const {
  const auto p = points.to(at::kDouble);
  const auto out = scale * at::matmul(p, rotation.to(p.device()).t()) + translation.to(p.device());
  return out.to(points.scalar_type());
}

at::Tensor Sim3::matrix() const { return make_transform(scale * rotation, translation); }

Sim3 umeyama_alignment(const at::Tensor& src_in, const at::Tensor& dst_in, const at::Tensor& weights_in,
                       bool with_scale) {
  TORCH_CHECK(src_in.dim() == 2 && src_in.size(1) == 3 && dst_in.sizes() == src_in.sizes(),
              "umeyama_alignment: src and dst must both be [N,3], got ", src_in.sizes(), " and ", dst_in.sizes());
  const auto src = src_in.to(at::kCPU, at::kDouble);
  const auto dst = dst_in.to(at::kCPU, at::kDouble);
  auto w = weights_in.defined() ? weights_in.to(at::kCPU, at::kDouble).reshape({-1})
                                : at::ones({src.size(0)}, src.options());
  TORCH_CHECK(w.size(0) == src.size(0), "umeyama_alignment: weights must be [N]");
  TORCH_CHECK((w >= 0).all().item<bool>(), "umeyama_alignment: weights must be >= 0");
  TORCH_CHECK((w > 0).sum().item<int64_t>() >= 3, "umeyama_alignment: needs at least 3 weighted points");
  const double total = w.sum().item<double>();
  w = w / total;
  const auto mu_s = (w.unsqueeze(1) * src).sum(0);
  const auto mu_d = (w.unsqueeze(1) * dst).sum(0);
  const auto cs = src - mu_s;
  const auto cd = dst - mu_d;
  const double var_s = (w * cs.pow(2).sum(1)).sum().item<double>();
  TORCH_CHECK(var_s > 1e-18, "umeyama_alignment: the source points are degenerate (zero variance)");
  const auto cov = at::matmul((w.unsqueeze(1) * cd).t(), cs);  // Σ w (d−μd)(s−μs)ᵀ
  const auto svd = at::linalg_svd(cov);
  const auto& u = std::get<0>(svd);
  const auto& d = std::get<1>(svd);
  const auto& vh = std::get<2>(svd);
  auto sign = at::ones({3}, src.options());
  if (at::linalg_det(u).item<double>() * at::linalg_det(vh).item<double>() < 0) sign[2] = -1.0;
  const auto rotation = at::matmul(u * sign.unsqueeze(0), vh);
  Sim3 out;
  out.scale = with_scale ? (d * sign).sum().item<double>() / var_s : 1.0;
  out.rotation = rotation;
  out.translation = mu_d - out.scale * at::matmul(rotation, mu_s);
  return out;
}

RobustAlignment robust_sim3(const at::Tensor& src, const at::Tensor& dst, const at::Tensor& weights, int64_t iterations,
                            bool with_scale) {
  TRIG_CHECK(src.dim() == 2 && src.size(1) == 3 && dst.sizes() == src.sizes(), "", "alignment",
             "expected src and dst [N,3] of one shape, got ", src.sizes(), " and ", dst.sizes());
  const auto s = src.to(at::kDouble), d = dst.to(at::kDouble);
  auto w0 = weights.defined() ? weights.to(at::kDouble).clamp_min(0) : at::ones({s.size(0)}, at::kDouble);
  w0 = at::where(s.isfinite().all(-1) & d.isfinite().all(-1) & w0.isfinite(), w0, at::zeros_like(w0));
  const auto active = w0 > 0;
  TRIG_CHECK(active.sum().item<int64_t>() >= 3, "", "alignment", "fewer than 3 finite, confident point pairs on the overlap");
  const auto ds = at::where(active.unsqueeze(-1), d, at::zeros_like(d));
  const auto da = d.index({active});
  const double spread = std::sqrt(std::max((da - da.mean(0)).square().sum(-1).mean().item<double>(), 1e-300));
  auto fit_with = [&](const at::Tensor& w) {
    try {
      return umeyama_alignment(at::where(active.unsqueeze(-1), s, at::zeros_like(s)), ds, w, with_scale);
    } catch (const c10::Error& e) {
      throw Error("", "alignment", std::string("the overlap is degenerate: ") + e.what_without_backtrace());
    }
  };
  // The median of a 3-D standard normal vector's norm: √(median of χ²₃) = √2.36597.
  constexpr double kChi3Median = 1.538172;
  auto fitted = w0;  // the weights of the last fit: the reported inliers and RMS are that fit's
  auto rho = active.to(at::kDouble);
  RobustAlignment out;
  out.transform = fit_with(fitted);
  const auto s_active = at::where(active.unsqueeze(-1), s, at::zeros_like(s));
  for (int64_t it = 0; it < iterations; ++it) {
    const auto r = (out.transform.apply(s_active) - ds).norm(2, -1);
    const double median = r.index({active}).median().item<double>();
    const double c = 4.685 * std::max(median / kChi3Median, 1e-9 * spread);
    const auto u = r / c;
    const auto biweight = at::where(u < 1 & active, (1 - u * u).square(), at::zeros_like(u));
    const auto w = w0 * biweight;
    if (w.count_nonzero().item<int64_t>() < 3) break;  // keep the last fit with at least 3 points
    out.transform = fit_with(w);
    fitted = w;
    rho = biweight;
  }
  const auto r = (out.transform.apply(s_active) - ds).norm(2, -1);
  out.inliers = (fitted > 0).sum().item<int64_t>();
  const double wsum = fitted.sum().item<double>();
  out.rms = wsum > 0 ? std::sqrt((fitted * r.square()).sum().item<double>() / wsum) : 0;
  out.robust_weights = rho;
  return out;
}

}  // namespace trig::geometry
