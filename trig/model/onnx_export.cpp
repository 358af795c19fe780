#include "trig/model/onnx_export.h"

#include <ATen/ATen.h>
#include <onnx/checker.h>
#include <onnx/defs/schema.h>
#include <onnx/onnx_pb.h>
#include <onnx/shape_inference/implementation.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>

#include <algorithm>
#include <chrono>
#include <functional>
#include <set>
#include <tuple>
#include <cmath>
#include <fstream>
#include <map>
#include <numeric>
#include <optional>

#include "trig/core/compat.h"
#include "trig/core/error.h"
#include "trig/core/log.h"
#include "trig/geometry/camera.h"

namespace trig::model {
namespace {

// Opset 17: what Debian's libonnx 1.12 knows, with LayerNormalization, and what TensorRT 8.6+ parses.
constexpr int64_t kOpset = 17;
constexpr int64_t kIrVersion = 8;                 // ONNX 1.12's IR version
constexpr int64_t kExternalMinBytes = 1024;       // smaller tensors stay inline, as onnx.save does
constexpr int64_t kExternalAlignment = 4096;      // page-aligned offsets, so that runtimes can map them

using Shape = std::vector<int64_t>;

// A value of the graph: its name and its static shape (every size is fixed at export).
struct V {
  std::string name;
  Shape shape;
  int64_t rank() const { return static_cast<int64_t>(shape.size()); }
  int64_t dim(int64_t i) const { return shape.at(static_cast<size_t>(i < 0 ? i + rank() : i)); }
};

int64_t numel(const Shape& s) { return std::accumulate(s.begin(), s.end(), int64_t{1}, std::multiplies<int64_t>()); }

struct Attr {
  enum Kind { kInt, kFloat, kInts, kString } kind;
  std::string name;
  int64_t i = 0;
  float f = 0;
  std::vector<int64_t> ints;
  std::string s;
};
Attr attr_int(std::string n, int64_t v) { return {Attr::kInt, std::move(n), v, 0, {}, {}}; }
Attr attr_float(std::string n, double v) { return {Attr::kFloat, std::move(n), 0, static_cast<float>(v), {}, {}}; }
Attr attr_ints(std::string n, std::vector<int64_t> v) { return {Attr::kInts, std::move(n), 0, 0, std::move(v), {}}; }
Attr attr_string(std::string n, std::string v) { return {Attr::kString, std::move(n), 0, 0, {}, std::move(v)}; }

Shape broadcast(const Shape& a, const Shape& b) {
  Shape out(std::max(a.size(), b.size()), 1);
  for (size_t i = 0; i < out.size(); ++i) {
    const int64_t da = i < out.size() - a.size() ? 1 : a[i - (out.size() - a.size())];
    const int64_t db = i < out.size() - b.size() ? 1 : b[i - (out.size() - b.size())];
    TORCH_CHECK(da == db || da == 1 || db == 1, "onnx export: shapes ", at::IntArrayRef(a), " and ", at::IntArrayRef(b),
                " do not broadcast");
    out[i] = std::max(da, db);
  }
  return out;
}

int32_t onnx_type(at::ScalarType t) {
  switch (t) {
    case at::kFloat: return onnx::TensorProto::FLOAT;
    case at::kHalf: return onnx::TensorProto::FLOAT16;
    case at::kLong: return onnx::TensorProto::INT64;
    case at::kBool: return onnx::TensorProto::BOOL;
    default: TORCH_CHECK(false, "onnx export: no ONNX type for ", t);
  }
}

void set_value_info(onnx::ValueInfoProto* info, const std::string& name, int32_t elem_type, const Shape& shape) {
  info->set_name(name);
  auto* tensor = info->mutable_type()->mutable_tensor_type();
  tensor->set_elem_type(elem_type);
  auto* dims = tensor->mutable_shape();
  for (int64_t d : shape) dims->add_dim()->set_dim_value(d);
}

// Where initializers go: inline in the model, or appended to one external-data file.
class WeightSink {
 public:
  WeightSink(std::filesystem::path data_file, bool external) : path_(std::move(data_file)), external_(external) {
    if (external_) {
      out_.open(path_, std::ios::binary | std::ios::trunc);
      TRIG_CHECK(out_.good(), path_.string(), "", "cannot open the external-data file for writing");
    }
  }
  void store(onnx::TensorProto* t, const at::Tensor& data) {
    const auto bytes = static_cast<int64_t>(data.numel() * data.element_size());
    total_ += bytes;
    if (!external_ || bytes < kExternalMinBytes) {
      t->set_raw_data(data.data_ptr(), static_cast<size_t>(bytes));
      return;
    }
    const int64_t pad = (kExternalAlignment - offset_ % kExternalAlignment) % kExternalAlignment;
    static const std::vector<char> zeros(kExternalAlignment, 0);
    out_.write(zeros.data(), pad);
    offset_ += pad;
    out_.write(static_cast<const char*>(data.data_ptr()), bytes);
    TRIG_CHECK(out_.good(), path_.string(), "", "writing ", bytes, " bytes of '", t->name(), "' failed (disk full?)");
    t->set_data_location(onnx::TensorProto::EXTERNAL);
    const auto entry = [&](const std::string& k, const std::string& v) {
      auto* e = t->add_external_data();
      e->set_key(k);
      e->set_value(v);
    };
    entry("location", path_.filename().string());
    entry("offset", std::to_string(offset_));
    entry("length", std::to_string(bytes));
    offset_ += bytes;
  }
  void close() {
    if (external_) {
      out_.close();
      TRIG_CHECK(!out_.fail(), path_.string(), "", "closing the external-data file failed");
    }
  }
  bool external() const { return external_; }
  int64_t total() const { return total_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  bool external_;
  std::ofstream out_;
  int64_t offset_ = 0, total_ = 0;
};

// The graph under construction: nodes with statically shaped values, and initializers named by the
// model's state-dict keys where they are parameters (weights of Linear layers are stored transposed,
// [in, out], for MatMul).
class Graph {
 public:
  // keys: the parameters' and buffers' data pointers -> {state-dict key, element count}.
  using Keys = std::map<const void*, std::pair<std::string, int64_t>>;
  Graph(onnx::GraphProto* graph, WeightSink* sink, bool fp16, Keys keys, int64_t attention_chunk = 0)
      : g_(graph), sink_(sink), fp16_(fp16), keys_(std::move(keys)), attention_chunk_(attention_chunk) {}

  // Query rows per attention chunk for a layer of `heads` heads over n tokens (batch b): 0 = plain.
  int64_t attention_rows(int64_t b, int64_t heads, int64_t n) const {
    if (attention_chunk_ > 0) return attention_chunk_ < n ? attention_chunk_ : 0;
    if (attention_chunk_ == 0) return 0;
    const int64_t row_bytes = b * heads * n * 4;  // one query row of float32 scores
    if (row_bytes * n <= (int64_t{256} << 20)) return 0;
    return std::max<int64_t>(1, (int64_t{64} << 20) / row_bytes);
  }
  int64_t chunked_layers = 0;

  // A constant computed from its key alone (e.g. the DPT UV table of one shape), stored once and
  // shared by every use.
  V shared_constant(const std::string& key, const std::function<at::Tensor()>& make, const std::string& hint) {
    if (const auto it = shared_.find(key); it != shared_.end()) return it->second;
    const auto v = constant(make(), hint);
    shared_.emplace(key, v);
    return v;
  }
  int64_t shared_constants(const std::string& prefix) const {
    int64_t n = 0;
    for (const auto& [k, v] : shared_) n += k.rfind(prefix, 0) == 0 ? 1 : 0;
    return n;
  }

  at::ScalarType compute() const { return fp16_ ? at::kHalf : at::kFloat; }
  bool fp16() const { return fp16_; }
  int64_t nodes() const { return g_->node_size(); }
  int64_t initializers() const { return g_->initializer_size(); }

  V input(const std::string& name, const Shape& shape) {
    set_value_info(g_->add_input(), name, onnx::TensorProto::FLOAT, shape);
    return {name, shape};
  }
  // Outputs are float32 in both precisions (`is_float32`: v already is); an output is a node's own name.
  void output(const std::string& name, const V& v, bool is_float32 = false) {
    const V x = fp16_ && !is_float32 ? cast(v, at::kFloat) : v;
    node("Identity", {x.name}, {name});
    set_value_info(g_->add_output(), name, onnx::TensorProto::FLOAT, v.shape);
  }

  // An initializer holding `t` (cast to `dtype`; float tensors default to the compute precision). A
  // parameter gets its state-dict key (plus `suffix` when stored transformed); the same tensor asked
  // for twice is stored once.
  V constant(const at::Tensor& t, const std::string& hint, std::optional<at::ScalarType> dtype = std::nullopt,
             const std::string& suffix = "") {
    const auto type = dtype ? *dtype : (t.is_floating_point() ? compute() : t.scalar_type());
    // Only parameters are looked up by address: they outlive the export, a temporary's address may
    // be reused by the next one.
    const auto key = keys_.find(t.data_ptr());
    const bool parameter = key != keys_.end() && key->second.second == t.numel() && t.numel() > 0;
    const auto cache_key = std::make_tuple(t.data_ptr(), static_cast<int>(type), suffix, t.sizes().vec(), t.strides().vec());
    if (parameter) {
      if (const auto it = cache_.find(cache_key); it != cache_.end()) return it->second;
    }
    std::string name = parameter ? key->second.first + suffix : unique(hint);
    if (used_.count(name)) name = unique(name);
    used_.insert(name);
    const auto data = t.detach().to(at::kCPU).to(type).contiguous();
    auto* init = g_->add_initializer();
    init->set_name(name);
    init->set_data_type(onnx_type(type));
    for (int64_t d : data.sizes()) init->add_dims(d);
    sink_->store(init, data);
    V v{name, data.sizes().vec()};
    if (parameter) cache_.emplace(cache_key, v);
    return v;
  }
  V scalar(double value, std::optional<at::ScalarType> dtype = std::nullopt) {
    const auto type = dtype.value_or(compute());
    const auto key = std::make_pair(value, static_cast<int>(type));
    if (const auto it = scalars_.find(key); it != scalars_.end()) return it->second;
    auto v = constant(at::full({}, value, at::TensorOptions().dtype(at::kDouble)), "scalar", type);
    scalars_.emplace(key, v);
    return v;
  }
  V ints(const std::vector<int64_t>& values) {
    if (const auto it = ints_.find(values); it != ints_.end()) return it->second;
    auto v = constant(at::tensor(values, at::kLong), "ints", at::kLong);
    ints_.emplace(values, v);
    return v;
  }

  std::vector<V> node_multi(const std::string& op, const std::vector<std::string>& inputs, const std::vector<Shape>& shapes,
                            const std::vector<Attr>& attrs = {}) {
    std::vector<std::string> outs;
    for (size_t i = 0; i < shapes.size(); ++i) outs.push_back(unique(op));
    node(op, inputs, outs, attrs);
    std::vector<V> vs;
    for (size_t i = 0; i < shapes.size(); ++i) vs.push_back({outs[i], shapes[i]});
    return vs;
  }
  V node1(const std::string& op, const std::vector<std::string>& inputs, const Shape& shape, const std::vector<Attr>& attrs = {}) {
    return node_multi(op, inputs, {shape}, attrs)[0];
  }

  // Elementwise and shape ops, with the output shape computed here.
  V binary(const std::string& op, const V& a, const V& b) { return node1(op, {a.name, b.name}, broadcast(a.shape, b.shape)); }
  V add(const V& a, const V& b) { return binary("Add", a, b); }
  V sub(const V& a, const V& b) { return binary("Sub", a, b); }
  V mul(const V& a, const V& b) { return binary("Mul", a, b); }
  V div(const V& a, const V& b) { return binary("Div", a, b); }
  V unary(const std::string& op, const V& x) { return node1(op, {x.name}, x.shape); }
  V cast(const V& x, at::ScalarType to) { return node1("Cast", {x.name}, x.shape, {attr_int("to", onnx_type(to))}); }

  V matmul(const V& a, const V& b) {
    TORCH_CHECK(a.rank() >= 2 && b.rank() >= 2 && a.dim(-1) == b.dim(-2), "onnx export: MatMul of ", at::IntArrayRef(a.shape),
                " and ", at::IntArrayRef(b.shape));
    Shape ba(a.shape.begin(), a.shape.end() - 2), bb(b.shape.begin(), b.shape.end() - 2);
    auto out = broadcast(ba, bb);
    out.push_back(a.dim(-2));
    out.push_back(b.dim(-1));
    return node1("MatMul", {a.name, b.name}, out);
  }
  V reshape(const V& x, Shape shape) {
    int64_t known = 1, infer = -1;
    for (size_t i = 0; i < shape.size(); ++i) {
      if (shape[i] == -1) infer = static_cast<int64_t>(i);
      else known *= shape[i];
    }
    if (infer >= 0) shape[static_cast<size_t>(infer)] = numel(x.shape) / known;
    TORCH_CHECK(numel(shape) == numel(x.shape), "onnx export: cannot reshape ", at::IntArrayRef(x.shape), " to ",
                at::IntArrayRef(shape));
    if (shape == x.shape) return x;
    return node1("Reshape", {x.name, ints(shape).name}, shape);
  }
  V transpose(const V& x, const std::vector<int64_t>& perm) {
    Shape out;
    for (int64_t p : perm) out.push_back(x.shape.at(static_cast<size_t>(p)));
    return node1("Transpose", {x.name}, out, {attr_ints("perm", perm)});
  }
  V concat(const std::vector<V>& xs, int64_t axis) {
    if (xs.size() == 1) return xs[0];
    Shape out = xs[0].shape;
    const auto a = static_cast<size_t>(axis < 0 ? axis + xs[0].rank() : axis);
    out[a] = 0;
    std::vector<std::string> names;
    for (const auto& x : xs) {
      out[a] += x.shape.at(a);
      names.push_back(x.name);
    }
    return node1("Concat", names, out, {attr_int("axis", axis)});
  }
  V slice(const V& x, int64_t axis, int64_t start, int64_t end) {
    const auto a = axis < 0 ? axis + x.rank() : axis;
    Shape out = x.shape;
    out[static_cast<size_t>(a)] = end - start;
    if (start == 0 && end == x.dim(a)) return x;
    return node1("Slice", {x.name, ints({start}).name, ints({end}).name, ints({a}).name}, out);
  }
  std::vector<V> split(const V& x, int64_t axis, const std::vector<int64_t>& sizes) {
    const auto a = axis < 0 ? axis + x.rank() : axis;
    std::vector<Shape> shapes;
    for (int64_t s : sizes) {
      Shape sh = x.shape;
      sh[static_cast<size_t>(a)] = s;
      shapes.push_back(sh);
    }
    return node_multi("Split", {x.name, ints(sizes).name}, shapes, {attr_int("axis", a)});
  }
  V squeeze(const V& x, int64_t axis) {
    Shape out = x.shape;
    out.erase(out.begin() + (axis < 0 ? axis + x.rank() : axis));
    return node1("Squeeze", {x.name, ints({axis}).name}, out);
  }
  V unsqueeze(const V& x, int64_t axis) {
    Shape out = x.shape;
    out.insert(out.begin() + (axis < 0 ? axis + x.rank() + 1 : axis), 1);
    return node1("Unsqueeze", {x.name, ints({axis}).name}, out);
  }
  V expand(const V& x, const Shape& shape) {
    if (x.shape == shape) return x;
    return node1("Expand", {x.name, ints(shape).name}, broadcast(x.shape, shape));
  }
  V gather(const V& x, const V& indices, int64_t axis) {
    const auto a = static_cast<size_t>(axis < 0 ? axis + x.rank() : axis);
    Shape out(x.shape.begin(), x.shape.begin() + static_cast<int64_t>(a));
    out.insert(out.end(), indices.shape.begin(), indices.shape.end());
    out.insert(out.end(), x.shape.begin() + static_cast<int64_t>(a) + 1, x.shape.end());
    return node1("Gather", {x.name, indices.name}, out, {attr_int("axis", axis)});
  }

  // The numerically sensitive ops: in float32 also when the graph computes in float16.
  V in_float32(const V& x, const std::function<V(const V&)>& f) {
    if (!fp16_) return f(x);
    return cast(f(cast(x, at::kFloat)), at::kHalf);
  }
  V softmax(const V& x) { return in_float32(x, [&](const V& y) { return node1("Softmax", {y.name}, y.shape, {attr_int("axis", -1)}); }); }
  V layer_norm(const V& x, const at::Tensor& weight, const at::Tensor& bias, double eps, int64_t dim) {
    const auto w = weight.defined() ? constant(weight, "ln_weight", at::kFloat) : constant(at::ones({dim}), "ln_ones", at::kFloat);
    const auto b = bias.defined() ? constant(bias, "ln_bias", at::kFloat) : constant(at::zeros({dim}), "ln_zeros", at::kFloat);
    return in_float32(x, [&](const V& y) {
      return node1("LayerNormalization", {y.name, w.name, b.name}, y.shape, {attr_int("axis", -1), attr_float("epsilon", eps)});
    });
  }
  V layer_norm(const V& x, torch::nn::LayerNormImpl& ln) {
    return layer_norm(x, ln.weight, ln.bias, ln.options.eps(), x.dim(-1));
  }
  // Exact GELU, 0.5·x·(1 + erf(x/√2)): opset 17 has no Gelu, and TensorRT fuses this pattern.
  V gelu(const V& x) {
    const auto e = unary("Erf", mul(x, scalar(M_SQRT1_2)));
    return mul(mul(x, scalar(0.5)), add(e, scalar(1.0)));
  }
  V silu(const V& x) { return mul(x, unary("Sigmoid", x)); }
  V linear(const V& x, torch::nn::LinearImpl& l) {
    auto y = matmul(x, constant(l.weight.t(), "linear_weight", std::nullopt, ".T"));
    return l.options.bias() ? add(y, constant(l.bias, "linear_bias")) : y;
  }
  V conv(const V& x, torch::nn::Conv2dImpl& c) {
    const auto& o = c.options;
    const auto* padding = compat::variant_get_if<torch::ExpandingArray<2>>(&o.padding());
    TORCH_CHECK(padding != nullptr && compat::variant_holds<torch::enumtype::kZeros>(o.padding_mode()),
                "onnx export: only explicit zero padding is supported in convolutions");
    const std::vector<int64_t> k = {(*o.kernel_size())[0], (*o.kernel_size())[1]}, s = {(*o.stride())[0], (*o.stride())[1]},
                               p = {(**padding)[0], (**padding)[1]}, d = {(*o.dilation())[0], (*o.dilation())[1]};
    Shape out = {x.dim(0), o.out_channels(), (x.dim(2) + 2 * p[0] - d[0] * (k[0] - 1) - 1) / s[0] + 1,
                 (x.dim(3) + 2 * p[1] - d[1] * (k[1] - 1) - 1) / s[1] + 1};
    std::vector<std::string> in = {x.name, constant(c.weight, "conv_weight").name};
    if (o.bias()) in.push_back(constant(c.bias, "conv_bias").name);
    return node1("Conv", in, out,
                 {attr_ints("kernel_shape", k), attr_ints("strides", s), attr_ints("pads", {p[0], p[1], p[0], p[1]}),
                  attr_ints("dilations", d), attr_int("group", o.groups())});
  }
  V conv_transpose(const V& x, torch::nn::ConvTranspose2dImpl& c) {
    const auto& o = c.options;
    const std::vector<int64_t> k = {(*o.kernel_size())[0], (*o.kernel_size())[1]}, s = {(*o.stride())[0], (*o.stride())[1]};
    const auto* padding = compat::variant_get_if<torch::ExpandingArray<2>>(&o.padding());
    TORCH_CHECK(padding != nullptr && (**padding)[0] == 0 && (**padding)[1] == 0 && (*o.output_padding())[0] == 0 &&
                    (*o.dilation())[0] == 1 && o.groups() == 1,
                "onnx export: only unpadded, undilated transposed convolutions are supported");
    Shape out = {x.dim(0), o.out_channels(), (x.dim(2) - 1) * s[0] + k[0], (x.dim(3) - 1) * s[1] + k[1]};
    std::vector<std::string> in = {x.name, constant(c.weight, "convt_weight").name};
    if (o.bias()) in.push_back(constant(c.bias, "convt_bias").name);
    return node1("ConvTranspose", in, out, {attr_ints("kernel_shape", k), attr_ints("strides", s)});
  }
  // Bilinear with align_corners=True to an explicit size (F.interpolate's and the DPT head's).
  V resize_bilinear(const V& x, int64_t h, int64_t w) {
    if (x.dim(2) == h && x.dim(3) == w) return x;
    return node1("Resize", {x.name, "", "", ints({x.dim(0), x.dim(1), h, w}).name}, {x.dim(0), x.dim(1), h, w},
                 {attr_string("mode", "linear"), attr_string("coordinate_transformation_mode", "align_corners")});
  }

 private:
  void node(const std::string& op, const std::vector<std::string>& inputs, const std::vector<std::string>& outputs,
            const std::vector<Attr>& attrs = {}) {
    auto* n = g_->add_node();
    n->set_op_type(op);
    n->set_name(op + "_" + std::to_string(g_->node_size()));
    for (const auto& i : inputs) n->add_input(i);
    for (const auto& o : outputs) n->add_output(o);
    for (const auto& a : attrs) {
      auto* p = n->add_attribute();
      p->set_name(a.name);
      switch (a.kind) {
        case Attr::kInt: p->set_type(onnx::AttributeProto::INT); p->set_i(a.i); break;
        case Attr::kFloat: p->set_type(onnx::AttributeProto::FLOAT); p->set_f(a.f); break;
        case Attr::kInts:
          p->set_type(onnx::AttributeProto::INTS);
          for (int64_t v : a.ints) p->add_ints(v);
          break;
        case Attr::kString: p->set_type(onnx::AttributeProto::STRING); p->set_s(a.s); break;
      }
    }
  }
  std::string unique(const std::string& hint) { return hint + "_" + std::to_string(counter_++); }

  onnx::GraphProto* g_;
  WeightSink* sink_;
  bool fp16_;
  Keys keys_;
  int64_t attention_chunk_;
  std::map<std::string, V> shared_;
  std::map<std::tuple<const void*, int, std::string, std::vector<int64_t>, std::vector<int64_t>>, V> cache_;
  std::map<std::pair<double, int>, V> scalars_;
  std::map<std::vector<int64_t>, V> ints_;
  std::set<std::string> used_;
  int64_t counter_ = 0;
};

// The RoPE of one attention layout as constants: x·cos + gather(x, rotation)·sin_signed, where the
// gather is the per-half rotate-half and its minus signs are folded into the sine table (exact:
// (−a)·s = −(a·s) in IEEE arithmetic).
struct RopeTables {
  V cos, sin_signed, rotation;
};

RopeTables rope_tables(Graph& g, const at::Tensor& positions, int64_t head_dim, double frequency) {
  // The tables are read off rope_2d itself, so that they cannot drift from the module: per half of the
  // head dim, rope(x)_j = x_j·cos_j ± x_partner(j)·sin_j with cos and sin equal in both quarters of the
  // half. With x = 1 on the first quarter of each half and 0 on the second, the first quarter gives
  // cos and the second +sin, exactly (products with 0 and 1).
  const int64_t q = head_dim / 4, n = positions.size(0);
  auto probe = at::zeros({1, 1, n, head_dim});
  probe.narrow(-1, 0, q).fill_(1);
  probe.narrow(-1, 2 * q, q).fill_(1);
  const auto r = rope_2d(probe, positions.unsqueeze(0), frequency).view({n, head_dim});
  const auto cos_q = r.narrow(-1, 0, q), sin_q = r.narrow(-1, q, q);
  const auto cos_x = r.narrow(-1, 2 * q, q), sin_x = r.narrow(-1, 3 * q, q);
  const auto cos = at::cat({cos_q, cos_q, cos_x, cos_x}, -1), sin = at::cat({sin_q, sin_q, sin_x, sin_x}, -1);
  std::vector<int64_t> rotation;
  std::vector<float> sign;
  for (int64_t half = 0; half < 2; ++half) {
    for (int64_t i = 0; i < q; ++i) rotation.push_back(half * 2 * q + q + i), sign.push_back(-1.f);
    for (int64_t i = 0; i < q; ++i) rotation.push_back(half * 2 * q + i), sign.push_back(1.f);
  }
  const auto signs = at::tensor(sign);
  return {g.constant(cos, "rope_cos"), g.constant(sin * signs, "rope_sin"), g.constant(at::tensor(rotation, at::kLong), "rope_rotation")};
}

V apply_rope(Graph& g, const V& x, const RopeTables& r) {
  return g.add(g.mul(x, r.cos), g.mul(g.gather(x, r.rotation, -1), r.sin_signed));
}

// AttentionImpl::forward on x [B, N, C] (no band).
V attention(Graph& g, AttentionImpl& a, const V& x, const RopeTables* rope) {
  const int64_t b = x.dim(0), n = x.dim(1), c = x.dim(2), h = a.options().num_heads, hd = c / h;
  auto qkv = g.transpose(g.reshape(g.linear(x, *a.qkv), {b, n, 3, h, hd}), {2, 0, 3, 1, 4});  // [3, B, H, N, hd]
  const auto parts = g.split(qkv, 0, {1, 1, 1});
  auto q = g.squeeze(parts[0], 0), k = g.squeeze(parts[1], 0);
  const auto v = g.squeeze(parts[2], 0);
  if (a.options().qk_norm) {
    q = g.layer_norm(q, *a.q_norm);
    k = g.layer_norm(k, *a.k_norm);
  }
  if (rope != nullptr && a.options().rope_frequency > 0) {
    q = apply_rope(g, q, *rope);
    k = apply_rope(g, k, *rope);
  }
  const auto qs = g.mul(q, g.scalar(1.0 / std::sqrt(static_cast<double>(hd))));
  const auto kt = g.transpose(k, {0, 1, 3, 2});
  V out;  // [B, H, N, hd]
  if (const int64_t rows = g.attention_rows(b, h, n); rows > 0) {
    // Query chunks: each row's softmax is over all keys, so every row is the plain form's.
    std::vector<int64_t> sizes;
    for (int64_t r = 0; r < n; r += rows) sizes.push_back(std::min(rows, n - r));
    std::vector<V> chunks;
    for (const auto& qc : g.split(qs, 2, sizes)) chunks.push_back(g.matmul(g.softmax(g.matmul(qc, kt)), v));
    out = g.concat(chunks, 2);
    ++g.chunked_layers;
  } else {
    out = g.matmul(g.softmax(g.matmul(qs, kt)), v);
  }
  return g.linear(g.reshape(g.transpose(out, {0, 2, 1, 3}), {b, n, c}), *a.proj);
}

V mlp(Graph& g, MlpImpl& m, const V& x) { return g.linear(g.gelu(g.linear(x, *m.fc1)), *m.fc2); }

V block(Graph& g, BlockImpl& blk, const V& x, const RopeTables* rope) {
  const auto y = g.add(x, g.mul(attention(g, *blk.attn, g.layer_norm(x, *blk.norm1), rope), g.constant(blk.ls1->gamma, "gamma")));
  return g.add(y, g.mul(mlp(g, *blk.mlp, g.layer_norm(y, *blk.norm2)), g.constant(blk.ls2->gamma, "gamma")));
}

// DinoVisionTransformerImpl::forward on images [N, 3, H, W] -> patch tokens [N, P, D].
V dino(Graph& g, DinoVisionTransformerImpl& m, const V& images) {
  const int64_t n = images.dim(0), h = images.dim(2), w = images.dim(3);
  auto x = g.conv(images, *m.patch_embed->proj);  // [N, D, hp, wp]
  const int64_t d = x.dim(1), p = x.dim(2) * x.dim(3);
  x = g.transpose(g.reshape(x, {n, d, p}), {0, 2, 1});
  // The position embedding for H×W, resampled once here; cls + its embedding is one constant.
  const auto pos = m.interpolate_pos_encoding(h, w, at::kFloat).detach();
  const auto first = g.expand(g.constant(m.cls_token.to(at::kFloat) + pos.narrow(1, 0, 1), "cls_token_pos"), {n, 1, d});
  const auto patches = g.add(x, g.constant(pos.narrow(1, 1, p), "pos_embed_resampled"));
  std::vector<V> parts = {first};
  const int64_t registers = m.options().num_register_tokens;
  if (m.register_tokens.defined()) parts.push_back(g.expand(g.constant(m.register_tokens, "register_tokens"), {n, registers, d}));
  parts.push_back(patches);
  x = g.concat(parts, 1);
  for (const auto& b : *m.blocks) x = block(g, *b->as<BlockImpl>(), x, nullptr);
  x = g.layer_norm(x, *m.norm);
  return g.slice(x, 1, 1 + registers, x.dim(1));
}

// prepare_prior in the graph: cam_from_ref [1,S,4,4], intrinsics [1,S,3,3] -> {pose encoding [1,S,9]
// with translations divided by the scale, scale [1]}. The degenerate-rig error of the native
// rig_scale cannot be raised in a graph: such a rig gives a tiny scale there (docs/export.md).
std::pair<V, V> prior_encoding(Graph& g, const V& cam_from_ref, const V& intrinsics, int64_t cameras, int64_t height,
                               int64_t width, const std::string& reference) {
  const int64_t s = cam_from_ref.dim(1);
  const auto rot = g.slice(g.slice(cam_from_ref, 2, 0, 3), 3, 0, 3);   // [1,S,3,3]
  const auto trans = g.slice(g.slice(cam_from_ref, 2, 0, 3), 3, 3, 4);  // [1,S,3,1]
  // Camera centres −Rᵀ·t of views [first, first + count), their mean distance from the reference.
  const auto mean_distance = [&](int64_t first, int64_t count) {
    const auto r = g.slice(rot, 1, first, first + count), t = g.slice(trans, 1, first, first + count);
    const auto centres = g.unary("Neg", g.matmul(g.transpose(r, {0, 1, 3, 2}), t));  // [1,n,3,1]
    const auto norms = g.node1("ReduceL2", {centres.name}, {1, count, 1}, {attr_ints("axes", {2}), attr_int("keepdims", 0)});
    return g.node1("ReduceMean", {norms.name}, {1}, {attr_ints("axes", {1, 2}), attr_int("keepdims", 0)});
  };
  V scale;
  if (reference == "rig" && cameras > 1) {
    scale = mean_distance(1, cameras - 1);
  } else if (s > 1) {
    const auto mean = mean_distance(1, s - 1);
    scale = g.node1("Max", {mean.name, g.scalar(geometry::kMinClipScale, at::kFloat).name}, {1});
  } else {
    scale = g.constant(at::ones({1}), "unit_scale", at::kFloat);
  }
  const auto t = g.reshape(g.div(g.reshape(trans, {1, s, 3}), g.reshape(scale, {1, 1, 1})), {1, s, 3});
  // quat_xyzw_from_rotation: four candidates from the best-conditioned component.
  const auto flat = g.reshape(rot, {1, s, 9});
  std::vector<V> m(9);
  for (int64_t i = 0; i < 9; ++i) m[static_cast<size_t>(i)] = g.slice(flat, 2, i, i + 1);  // [1,S,1]
  const auto M = [&](int i, int j) { return m[static_cast<size_t>(3 * i + j)]; };
  const auto one = g.scalar(1.0, at::kFloat);
  const auto q_abs_sq = g.concat({g.add(g.add(g.add(one, M(0, 0)), M(1, 1)), M(2, 2)),
                                  g.sub(g.sub(g.add(one, M(0, 0)), M(1, 1)), M(2, 2)),
                                  g.sub(g.add(g.sub(one, M(0, 0)), M(1, 1)), M(2, 2)),
                                  g.add(g.sub(g.sub(one, M(0, 0)), M(1, 1)), M(2, 2))},
                                 2);  // [1,S,4]
  const auto q_abs = g.unary("Sqrt", g.node1("Max", {q_abs_sq.name, g.scalar(0.0, at::kFloat).name}, q_abs_sq.shape));
  const auto qa = [&](int64_t c) { return g.slice(q_abs, 2, c, c + 1); };
  const auto sq = [&](int64_t c) { return g.mul(qa(c), qa(c)); };
  const auto row = [&](std::vector<V> xs) { return g.unsqueeze(g.concat(xs, 2), 2); };  // [1,S,1,4]
  const auto candidates = g.concat(
      {row({sq(0), g.sub(M(2, 1), M(1, 2)), g.sub(M(0, 2), M(2, 0)), g.sub(M(1, 0), M(0, 1))}),
       row({g.sub(M(2, 1), M(1, 2)), sq(1), g.add(M(1, 0), M(0, 1)), g.add(M(0, 2), M(2, 0))}),
       row({g.sub(M(0, 2), M(2, 0)), g.add(M(1, 0), M(0, 1)), sq(2), g.add(M(1, 2), M(2, 1))}),
       row({g.sub(M(1, 0), M(0, 1)), g.add(M(2, 0), M(0, 2)), g.add(M(2, 1), M(1, 2)), sq(3)})},
      2);  // [1,S,4,4]
  const auto floor = g.node1("Max", {q_abs.name, g.scalar(0.1, at::kFloat).name}, q_abs.shape);
  const auto scaled = g.div(candidates, g.unsqueeze(g.mul(g.scalar(2.0, at::kFloat), floor), 3));
  const auto best = g.node1("ArgMax", {q_abs.name}, {1, s, 1}, {attr_int("axis", 2), attr_int("keepdims", 1)});
  const auto index = g.expand(g.unsqueeze(best, 3), {1, s, 1, 4});
  const auto rijk = g.squeeze(g.node1("GatherElements", {scaled.name, index.name}, {1, s, 1, 4}, {attr_int("axis", 2)}), 2);
  const auto ijkr = g.concat({g.slice(rijk, 2, 1, 4), g.slice(rijk, 2, 0, 1)}, 2);
  const auto negative = g.node1("Less", {g.slice(ijkr, 2, 3, 4).name, g.scalar(0.0, at::kFloat).name}, {1, s, 1});
  const auto quat = g.node1("Where", {negative.name, g.unary("Neg", ijkr).name, ijkr.name}, {1, s, 4});
  // FoV from the focal lengths.
  const auto k = g.reshape(intrinsics, {1, s, 9});
  const auto fx = g.slice(k, 2, 0, 1), fy = g.slice(k, 2, 4, 5);
  const auto fov = [&](double half_size, const V& f) {
    return g.mul(g.scalar(2.0, at::kFloat), g.unary("Atan", g.div(g.scalar(half_size, at::kFloat), f)));
  };
  return {g.concat({t, quat, fov(height / 2.0, fy), fov(width / 2.0, fx)}, 2), scale};
}

// Layer outputs the heads read: AggregatorImpl::forward (batch 1, no band) in the graph.
struct AggregatorGraph {
  std::map<int64_t, V> layers;  // [1, S, P', 2D]
  int64_t patch_start_idx = 0;
};

AggregatorGraph aggregator(Graph& g, AggregatorImpl& agg, const V& images, int64_t frames, const std::optional<V>& pose_encoding,
                           const std::set<int64_t>& keep) {
  const auto& o = agg.options();
  const int64_t s = images.dim(1), h = images.dim(3), w = images.dim(4), t = frames, c = s / frames, d = o.embed_dim;
  const int64_t hp = h / o.patch_size, wp = w / o.patch_size, registers = o.num_register_tokens, pp = 1 + registers + hp * wp;
  // ImageNet normalisation as the native path computes it ((x − mean) / std), then DINOv2.
  const auto stats = [&](std::vector<float> v, const std::string& name) {
    return g.constant(at::tensor(v).view({1, 1, 3, 1, 1}), name, at::kFloat);
  };
  auto x = g.div(g.sub(images, stats({0.485f, 0.456f, 0.406f}, "imagenet_mean")), stats({0.229f, 0.224f, 0.225f}, "imagenet_std"));
  if (g.fp16()) x = g.cast(x, at::kHalf);
  const auto patches = dino(g, *agg.patch_embed, g.reshape(x, {s, 3, h, w}));  // [S, P, D]

  // The prior's camera-token injections, one [S, 1, D] per site.
  std::optional<V> z_geo;
  const auto prior = o.prior;
  if (pose_encoding && prior == PriorType::kDecoupled) {
    const auto e = g.reshape(*pose_encoding, {1, t, c, 9});
    const auto z_traj = g.unsqueeze(g.linear(g.squeeze(g.slice(e, 2, 0, 1), 2), *agg.traj_encoder), 2);  // [1,T,1,D]
    const auto z_rig = g.unsqueeze(g.linear(g.squeeze(g.slice(e, 1, 0, 1), 1), *agg.rig_encoder), 1);    // [1,1,C,D]
    z_geo = g.reshape(g.add(z_traj, z_rig), {1, s, d});
  }
  const auto injection = [&](int64_t site) -> V {
    auto& adapter = *agg.camera_adapters[static_cast<size_t>(site)]->as<torch::nn::LinearImpl>();
    std::optional<V> z = z_geo;
    if (pose_encoding && prior == PriorType::kEntangled)
      z = g.linear(*pose_encoding, *agg.pose_embeddings[static_cast<size_t>(site)]->as<torch::nn::LinearImpl>());
    if (!z) {
      // No prior given: the adapter of a zero encoding (its bias), as the native path computes it.
      return g.constant(adapter.forward(at::zeros({s, 1, d}, agg.camera_token.options())), "camera_adapter_bias");
    }
    return g.reshape(g.linear(*z, adapter), {s, 1, d});
  };
  const auto special = [&](const at::Tensor& token, const std::string& name) {
    const int64_t n = token.size(2);
    const auto first = token.narrow(1, 0, 1).expand({1, 1, n, d});
    const auto rest = token.narrow(1, 1, 1).expand({1, s - 1, n, d});
    return g.constant(at::cat({first, rest}, 1).reshape({s, n, d}), name);
  };
  auto camera = special(agg.camera_token, "camera_tokens");
  const int64_t sites = agg.num_injection_sites();
  if (sites > 0) camera = g.add(camera, injection(0));
  auto tokens = g.concat({camera, special(agg.register_token, "register_tokens_aggregator"), patches}, 1);  // [S, P', D]

  // RoPE tables per layout: one frame, one camera's T frames, all S views.
  const auto positions = patch_positions(1, hp, wp, 1 + registers, at::kCPU).squeeze(0);  // [P', 2]
  const int64_t hd = d / o.num_heads;
  std::optional<RopeTables> rope_frame, rope_time, rope_all;
  const auto uses = [&](BlockKind kind) {
    for (const auto& layer : agg.schedule())
      if (std::find(layer.begin(), layer.end(), kind) != layer.end()) return true;
    return false;
  };
  if (o.rope_frequency > 0) {  // only the layouts the schedule runs: an unused initializer is a warning in runtimes
    rope_frame = rope_tables(g, positions, hd, o.rope_frequency);
    if (uses(BlockKind::kTemporal)) rope_time = rope_tables(g, positions.repeat({t, 1}), hd, o.rope_frequency);
    if (uses(BlockKind::kGlobal)) rope_all = rope_tables(g, positions.repeat({s, 1}), hd, o.rope_frequency);
  }
  const auto ptr = [](const std::optional<RopeTables>& r) { return r ? &*r : nullptr; };

  AggregatorGraph out;
  out.patch_start_idx = 1 + registers;
  int64_t site = 1;
  const auto& plan = agg.schedule();

  for (size_t l = 0; l < plan.size(); ++l) {
    std::optional<V> first_frame;
    for (auto kind : plan[l]) {
      auto& blk = agg.block_at(l, kind);
      switch (kind) {
        case BlockKind::kFrame:
        case BlockKind::kRigFrame:
          tokens = block(g, blk, tokens, ptr(rope_frame));
          break;
        case BlockKind::kTemporal: {
          auto streams = g.reshape(g.transpose(g.reshape(tokens, {1, t, c, pp, d}), {0, 2, 1, 3, 4}), {c, t * pp, d});
          streams = block(g, blk, streams, ptr(rope_time));
          tokens = g.reshape(g.transpose(g.reshape(streams, {1, c, t, pp, d}), {0, 2, 1, 3, 4}), {s, pp, d});
          break;
        }
        case BlockKind::kGlobal:
          tokens = g.reshape(block(g, blk, g.reshape(tokens, {1, s * pp, d}), ptr(rope_all)), {s, pp, d});
          break;
      }
      if (kind == BlockKind::kFrame || kind == BlockKind::kRigFrame) {
        if (sites > 0) {
          tokens = g.concat({g.add(g.slice(tokens, 1, 0, 1), injection(site++)), g.slice(tokens, 1, 1, pp)}, 1);
        }
        if (!first_frame) first_frame = tokens;
      }
    }
    if (keep.count(static_cast<int64_t>(l))) {
      out.layers[static_cast<int64_t>(l)] = g.reshape(g.concat({*first_frame, tokens}, -1), {1, s, pp, 2 * d});
    }
  }
  return out;
}

// CameraHeadImpl::forward (no band): the last iteration's activated pose encoding [1, S, 9].
V camera_head(Graph& g, CameraHeadImpl& head, const V& tokens, int64_t iterations) {
  const int64_t s = tokens.dim(1), d = head.options().dim_in;
  const auto c = g.layer_norm(g.reshape(g.slice(tokens, 2, 0, 1), {1, s, d}), *head.token_norm);
  const auto c_normed = g.layer_norm(c, at::Tensor(), at::Tensor(), 1e-6, d);
  auto& modulation = *head.poseLN_modulation[1]->as<torch::nn::LinearImpl>();
  // Iteration 0 embeds the constant empty pose token: its modulation is a constant too.
  std::vector<V> mod0;
  {
    const auto embedded = head.embed_pose->forward(head.empty_pose_tokens.expand({1, s, kPoseEncodingDim}));
    const auto chunks = head.poseLN_modulation->forward(embedded).chunk(3, -1);
    // shift, 1 + scale (folded here as the native path computes it), gate
    mod0 = {g.constant(chunks[0].contiguous(), "camera_shift0"), g.constant(1 + chunks[1], "camera_one_plus_scale0"),
            g.constant(chunks[2].contiguous(), "camera_gate0")};
  }
  std::optional<V> pose;
  for (int64_t it = 0; it < iterations; ++it) {
    std::vector<V> mod = mod0;
    if (it > 0) {
      mod = g.split(g.linear(g.silu(g.linear(*pose, *head.embed_pose)), modulation), -1, {d, d, d});
      mod[1] = g.add(mod[1], g.scalar(1.0));
    }
    auto x = g.add(g.mul(mod[2], g.add(g.mul(c_normed, mod[1]), mod[0])), c);
    for (const auto& b : *head.trunk) x = block(g, *b->as<BlockImpl>(), x, nullptr);
    const auto delta = mlp(g, *head.pose_branch, g.layer_norm(x, *head.trunk_norm));
    pose = it == 0 ? delta : g.add(*pose, delta);
  }
  return g.concat({g.slice(*pose, -1, 0, 7), g.unary("Relu", g.slice(*pose, -1, 7, 9))}, -1);
}

// The heads' output activations, in float32 (the result stays float32 in both precisions).
V head_activation(Graph& g, const V& x, HeadActivation a) {
  const V y = g.fp16() ? g.cast(x, at::kFloat) : x;
  {
    switch (a) {
      case HeadActivation::kExp: return g.unary("Exp", y);
      case HeadActivation::kExpPlusOne: return g.add(g.unary("Exp", y), g.scalar(1.0, at::kFloat));
      case HeadActivation::kInvLog:
        return g.mul(g.unary("Sign", y), g.sub(g.unary("Exp", g.unary("Abs", y)), g.scalar(1.0, at::kFloat)));
      case HeadActivation::kLinear: break;
    }
    return y;
  }
}

// DptHeadImpl::forward for all S views at once -> {values [1,S,H,W,od−1], confidence [1,S,H,W]}.
std::pair<V, V> dpt_head(Graph& g, DptHeadImpl& head, const std::map<int64_t, V>& layers, int64_t height, int64_t width,
                         int64_t patch_start_idx) {
  const auto& o = head.options();
  const int64_t ps = o.patch_size, hp = height / ps, wp = width / ps, c = o.dim_in;
  const int64_t s = layers.begin()->second.dim(1);
  const auto uv = [&](const V& x) {
    if (!o.pos_embed) return x;
    // One table per shape for the whole graph: the depth and point heads share it (78 MB each at
    // 294×518 for the last level).
    const std::string key = "uv:" + std::to_string(x.dim(1)) + "x" + std::to_string(x.dim(2)) + "x" + std::to_string(x.dim(3)) +
                            "@" + std::to_string(width) + "x" + std::to_string(height);
    const auto table = g.shared_constant(key, [&] {
      auto t = at::zeros({1, x.dim(1), x.dim(2), x.dim(3)});
      add_uv_position_embedding_(t, width, height);
      return t;
    }, "uv_embedding");
    return g.add(x, table);
  };
  const auto rcu = [&](ResidualConvUnitImpl& u, const V& x) {
    const auto r = g.unary("Relu", x);
    return g.add(g.conv(g.unary("Relu", g.conv(r, *u.conv1)), *u.conv2), r);
  };
  const auto fuse = [&](FeatureFusionBlockImpl& f, const V& x, const std::optional<V>& skip, int64_t oh, int64_t ow) {
    auto out = skip ? g.add(rcu(*f.resConfUnit1, *skip), x) : x;
    out = rcu(*f.resConfUnit2, out);
    return g.conv(g.resize_bilinear(out, oh, ow), *f.out_conv);
  };
  auto& sc = *head.scratch;
  std::vector<V> levels;
  for (size_t l = 0; l < 4; ++l) {
    const auto& tokens = layers.at(o.intermediate_layer_idx[l]);
    auto x = g.reshape(g.slice(tokens, 2, patch_start_idx, tokens.dim(2)), {s, hp * wp, c});
    x = g.layer_norm(x, *head.norm);
    x = g.transpose(g.reshape(x, {s, hp, wp, c}), {0, 3, 1, 2});
    x = uv(g.conv(x, *head.projects[l]->as<torch::nn::Conv2dImpl>()));
    if (l == 0 || l == 1) x = g.conv_transpose(x, *head.resize_layers[l]->as<torch::nn::ConvTranspose2dImpl>());
    if (l == 3) x = g.conv(x, *head.resize_layers[l]->as<torch::nn::Conv2dImpl>());
    levels.push_back(x);
  }
  const auto l1 = g.conv(levels[0], *sc.layer1_rn), l2 = g.conv(levels[1], *sc.layer2_rn);
  const auto l3 = g.conv(levels[2], *sc.layer3_rn), l4 = g.conv(levels[3], *sc.layer4_rn);
  auto out = fuse(*sc.refinenet4, l4, std::nullopt, l3.dim(2), l3.dim(3));
  out = fuse(*sc.refinenet3, out, l3, l2.dim(2), l2.dim(3));
  out = fuse(*sc.refinenet2, out, l2, l1.dim(2), l1.dim(3));
  out = fuse(*sc.refinenet1, out, l1, out.dim(2) * 2, out.dim(3) * 2);
  out = g.conv(out, *sc.output_conv1);
  out = uv(g.resize_bilinear(out, hp * ps, wp * ps));
  out = g.conv(g.unary("Relu", g.conv(out, *sc.output_conv2[0]->as<torch::nn::Conv2dImpl>())),
               *sc.output_conv2[2]->as<torch::nn::Conv2dImpl>());  // [S, od, H, W]
  const int64_t od = o.output_dim, oh = out.dim(2), ow = out.dim(3);
  const auto values = g.reshape(g.transpose(head_activation(g, g.slice(out, 1, 0, od - 1), o.activation), {0, 2, 3, 1}),
                                {1, s, oh, ow, od - 1});
  const auto conf = g.reshape(head_activation(g, g.slice(out, 1, od - 1, od), o.conf_activation), {1, s, oh, ow});
  return {values, conf};
}

int64_t parameter_bytes(const TrigModelImpl& model, bool fp16) {
  int64_t total = 0;
  for (const auto& p : model.parameters()) total += p.numel() * (fp16 ? 2 : 4);
  return total;
}

}  // namespace

bool onnx_needs_external_data(int64_t weight_bytes) {
  // Headroom for the graph, the folded constants and protobuf's own framing.
  return weight_bytes > kOnnxProtobufLimit - (int64_t{128} << 20);
}

OnnxExportSummary export_onnx(TrigModelImpl& model, const ExportSpec& spec, const std::filesystem::path& output,
                              const OnnxExportOptions& options) {
  const auto& mo = model.options();
  const std::string file = output.string();
  TRIG_CHECK(!mo.causal.enabled, file, "model.causal",
             "the ONNX export writes the batch forward; a causal model streams through TrigModel::step, which it does "
             "not export (export the model with model.causal.enabled: false for clip inference)");
  TRIG_CHECK(spec.frames > 0 && spec.cameras > 0, file, "--frames/--cameras", "must be positive, got ", spec.frames, " x ",
             spec.cameras);
  TRIG_CHECK(spec.height % mo.patch_size == 0 && spec.width % mo.patch_size == 0 && spec.height > 0 && spec.width > 0, file,
             "--height/--width", "must be positive multiples of the patch size ", mo.patch_size, ", got ", spec.height, "x",
             spec.width);
  const auto folder = output.has_parent_path() ? output.parent_path() : std::filesystem::path(".");
  TRIG_CHECK(std::filesystem::is_directory(folder), file, "", "the output folder ", folder.string(), " does not exist");
  TRIG_CHECK(options.external_data == "auto" || options.external_data == "always" || options.external_data == "never", file,
             "--external-data", "must be auto, always or never, got '", options.external_data, "'");
  TRIG_CHECK(!spec.with_prior || mo.prior.type != "none", file, "--with-prior", "this model has no prior (model.prior.type: none)");

  const auto t0 = std::chrono::steady_clock::now();
  model.eval();
  at::NoGradGuard no_grad;
  const int64_t weights = parameter_bytes(model, options.fp16);
  const bool external = options.external_data == "always" || (options.external_data == "auto" && onnx_needs_external_data(weights));
  TRIG_CHECK(external || !onnx_needs_external_data(weights), file, "--external-data",
             "the weights (", weights >> 20, " MiB) exceed what one ONNX file may hold (2 GiB); use --external-data auto");

  Graph::Keys keys;
  for (const auto& p : model.named_parameters()) keys.emplace(p.value().data_ptr(), std::make_pair(p.key(), p.value().numel()));
  for (const auto& b : model.named_buffers()) keys.emplace(b.value().data_ptr(), std::make_pair(b.key(), b.value().numel()));

  onnx::ModelProto proto;
  proto.set_ir_version(kIrVersion);
  proto.set_producer_name("trig_export");
  proto.set_model_version(1);
  proto.set_doc_string("TRIG model '" + mo.name + "' at " + std::to_string(spec.frames) + " frames x " +
                       std::to_string(spec.cameras) + " cameras, " + std::to_string(spec.width) + "x" +
                       std::to_string(spec.height) + (options.fp16 ? ", float16" : ", float32"));
  auto* opset = proto.add_opset_import();
  opset->set_domain("");
  opset->set_version(kOpset);
  auto* graph = proto.mutable_graph();
  graph->set_name(mo.name);
  auto data_file = output;
  data_file += ".data";
  WeightSink sink(data_file, external);
  TRIG_CHECK(options.attention_chunk >= -1, file, "--attention-chunk", "must be -1 (auto), 0 (plain) or a row count, got ",
             options.attention_chunk);
  Graph g(graph, &sink, options.fp16, keys, options.attention_chunk);

  const int64_t s = spec.frames * spec.cameras;
  const auto images = g.input("images", {1, s, 3, spec.height, spec.width});
  std::optional<V> encoding, scale;
  if (spec.with_prior) {
    const auto cam_from_ref = g.input("cam_from_ref", {1, s, 4, 4});
    const auto intrinsics = g.input("intrinsics", {1, s, 3, 3});
    auto [enc, sc] = prior_encoding(g, cam_from_ref, intrinsics, spec.cameras, spec.height, spec.width, mo.prior.scale);
    encoding = g.fp16() ? g.cast(enc, at::kHalf) : enc;
    scale = sc;
  }
  std::set<int64_t> keep(mo.dpt.layers.begin(), mo.dpt.layers.end());
  keep.insert(mo.depth - 1);
  const auto agg = aggregator(g, *model.aggregator, images, spec.frames, encoding, keep);
  if (!model.camera_head.is_empty()) {
    g.output("pose_enc", camera_head(g, *model.camera_head, agg.layers.at(mo.depth - 1), mo.camera_head.iterations));
  }
  if (!model.depth_head.is_empty()) {
    const auto [depth, conf] = dpt_head(g, *model.depth_head, agg.layers, spec.height, spec.width, agg.patch_start_idx);
    g.output("depth", depth, /*is_float32=*/true);
    g.output("depth_conf", conf, true);
  }
  if (!model.point_head.is_empty()) {
    const auto [points, conf] = dpt_head(g, *model.point_head, agg.layers, spec.height, spec.width, agg.patch_start_idx);
    g.output("world_points", points, true);
    g.output("world_points_conf", conf, true);
  }
  if (scale) g.output("scale", *scale, /*is_float32=*/true);
  sink.close();

  OnnxExportSummary summary;
  summary.nodes = g.nodes();
  summary.initializers = g.initializers();
  summary.weight_bytes = sink.total();
  summary.external = external;
  if (external) summary.data_file = data_file;
  summary.chunked_attention_layers = g.chunked_layers;
  summary.uv_tables = g.shared_constants("uv:");
  const auto size = static_cast<int64_t>(proto.ByteSizeLong());
  TRIG_CHECK(size < kOnnxProtobufLimit, file, "--external-data", "the model is ", size >> 20,
             " MiB, over ONNX's 2 GiB limit for one file; use --external-data always");
  {
    std::ofstream out(output, std::ios::binary | std::ios::trunc);
    TRIG_CHECK(out.good(), file, "", "cannot open for writing");
    TRIG_CHECK(proto.SerializeToOstream(&out), file, "", "writing the model failed (disk full?)");
  }
  if (!external) std::filesystem::remove(data_file);
  summary.file_bytes = static_cast<int64_t>(std::filesystem::file_size(output));
  spdlog::info("onnx: {} nodes, {} initializers, {:.1f} MB of weights{}, {} attention layers in query chunks, {:.1f} s",
               summary.nodes, summary.initializers, summary.weight_bytes / 1e6,
               external ? " in " + data_file.filename().string() : std::string(), summary.chunked_attention_layers,
               std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  return summary;
}

void check_onnx(const std::filesystem::path& path) {
  const std::string file = path.string();
  TRIG_CHECK(std::filesystem::is_regular_file(path), file, "", "no such file");
  try {
    onnx::checker::check_model(file);  // reads external data relative to the file's folder
  } catch (const std::exception& e) {
    TRIG_FAIL(file, "", "ONNX checker: ", e.what());
  }
  onnx::ModelProto model;
  {
    std::ifstream in(path, std::ios::binary);
    TRIG_CHECK(in.good() && model.ParseFromIstream(&in), file, "", "not a readable ONNX model (truncated or corrupted)");
  }
  // Strict shape inference from the inputs alone: the declared output shapes are cleared, inferred,
  // and must come back as declared.
  std::vector<std::string> declared;
  for (auto& out : *model.mutable_graph()->mutable_output()) {
    declared.push_back(out.type().SerializeAsString());
    out.mutable_type()->mutable_tensor_type()->clear_shape();
  }
  try {
    onnx::ShapeInferenceOptions options{/*check_type=*/true, /*error_mode=*/1, /*enable_data_propagation=*/false};
    onnx::shape_inference::InferShapes(model, onnx::OpSchemaRegistry::Instance(), options);
  } catch (const std::exception& e) {
    TRIG_FAIL(file, "", "ONNX shape inference: ", e.what());
  }
  for (int i = 0; i < model.graph().output_size(); ++i) {
    const auto& out = model.graph().output(i);
    TRIG_CHECK(out.type().SerializeAsString() == declared[static_cast<size_t>(i)], file, out.name(),
               "shape inference gives ", out.type().ShortDebugString(), ", not the declared type");
  }
}

}  // namespace trig::model
