#include "trig/geometry/umeyama.h"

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

}  // namespace trig::geometry
