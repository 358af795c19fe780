#include "trig/data/synth.h"

#include <ATen/Parallel.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <thread>

#include "trig/core/error.h"
#include "trig/data/prepared.h"
#include "trig/geometry/transform.h"

namespace trig::data {

// ---- acceleration structures ------------------------------------------------------------------

struct SynthWorld::Index {
  // Road raster: the nearest path segment for each 1 m cell near the road (−1: none).
  double rx0 = 0, ry0 = 0, rcell = 1;
  int64_t rnx = 0, rny = 0;
  std::vector<int32_t> raster;
  // Object grid (4 m cells over the objects' footprints), cell lists in CSR form; ids < boxes.size()
  // are boxes, the rest cylinders.
  double gx0 = 0, gy0 = 0, gcell = 4;
  int64_t gnx = 0, gny = 0;
  std::vector<uint32_t> offsets, items;
  double zmax = 0;  // top of the tallest object
  std::vector<double> box_cos, box_sin;
};

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// ---- small vector type for the hot loop ----
struct V3 {
  double x = 0, y = 0, z = 0;
};
inline V3 operator+(V3 a, V3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline V3 operator*(V3 a, double s) { return {a.x * s, a.y * s, a.z * s}; }
inline V3 operator*(V3 a, V3 b) { return {a.x * b.x, a.y * b.y, a.z * b.z}; }
inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline double norm(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 lerp(V3 a, V3 b, double t) { return a + (b - a) * t; }
inline V3 v3(const Eigen::Vector3d& e) { return {e.x(), e.y(), e.z()}; }
inline V3 grey(double g) { return {g, g, g}; }

// ---- deterministic hashing, noise and random numbers ----
inline uint64_t mix64(uint64_t z) {  // splitmix64 finaliser
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}
inline uint64_t hash2(int64_t x, int64_t y, uint64_t seed) {
  return mix64(mix64(seed ^ (static_cast<uint64_t>(x) * 0x9E3779B97F4A7C15ull)) ^
               (static_cast<uint64_t>(y) * 0xC2B2AE3D27D4EB4Full));
}
inline double unit01(uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-53; }
inline double fade(double t) { return t * t * (3 - 2 * t); }

// Value noise in [0,1) on the integer lattice.
double value_noise(double x, double y, uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<int64_t>(fx), iy = static_cast<int64_t>(fy);
  const double tx = fade(x - fx), ty = fade(y - fy);
  const double a = unit01(hash2(ix, iy, seed)), b = unit01(hash2(ix + 1, iy, seed));
  const double c = unit01(hash2(ix, iy + 1, seed)), d = unit01(hash2(ix + 1, iy + 1, seed));
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

// Fractal noise in about [-1,1] (mean 0): octaves from `wavelength` metres, each half the previous;
// an octave fades out as its wavelength approaches two pixel footprints, a cheap low-pass that keeps
// distant texture from aliasing into view-dependent noise.
double fbm(double x, double y, uint64_t seed, double wavelength, int octaves, double footprint) {
  double sum = 0, total = 0, amp = 1, lambda = wavelength;
  for (int k = 0; k < octaves; ++k) {
    const double w = std::clamp((lambda / footprint - 2.0) * 0.5, 0.0, 1.0);
    if (w > 0) sum += amp * w * (2 * value_noise(x / lambda, y / lambda, mix64(seed + k)) - 1);
    total += amp;
    amp *= 0.5;
    lambda *= 0.5;
  }
  return sum / total;
}

// Portable uniform numbers from mt19937_64 (its sequence is fixed by the standard; <random>'s
// distributions are not).
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}
  double uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  int64_t integer(int64_t lo, int64_t hi) {  // inclusive
    return lo + std::min<int64_t>(hi - lo, static_cast<int64_t>(uniform() * static_cast<double>(hi - lo + 1)));
  }
  bool chance(double p) { return uniform() < p; }
  uint64_t bits() { return engine_(); }

 private:
  std::mt19937_64 engine_;
};

// ---- ray / primitive intersections (rays are o + t·d, d not normalised) ----
constexpr double kTiny = 1e-300;

// Entry t of the ray into box b in (tmin, tmax), or kInf; `face` 0..5 = −x, +x, −y, +y, −z, +z (local).
inline double hit_box(const SynthBox& b, double c, double s, V3 o, V3 d, double tmin, double tmax, int& face) {
  const double px = o.x - b.center.x(), py = o.y - b.center.y();
  const double lo[3] = {c * px + s * py, -s * px + c * py, o.z - b.base};
  const double ld[3] = {c * d.x + s * d.y, -s * d.x + c * d.y, d.z};
  const double lmin[3] = {-b.half_length, -b.half_width, 0.0};
  const double lmax[3] = {b.half_length, b.half_width, b.height};
  double tn = -kInf, tf = kInf;
  int fn = -1;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(ld[a]) < kTiny) {
      if (lo[a] < lmin[a] || lo[a] > lmax[a]) return kInf;
      continue;
    }
    const double inv = 1.0 / ld[a];
    double t1 = (lmin[a] - lo[a]) * inv, t2 = (lmax[a] - lo[a]) * inv;
    int f1 = 2 * a;  // entering through the min face when travelling +
    if (t1 > t2) {
      std::swap(t1, t2);
      f1 = 2 * a + 1;
    }
    if (t1 > tn) {
      tn = t1;
      fn = f1;
    }
    if (t2 < tf) tf = t2;
    if (tn > tf) return kInf;
  }
  if (fn < 0 || tn <= tmin || tn >= tmax) return kInf;  // inside (or behind) counts as a miss
  face = fn;
  return tn;
}

inline V3 box_normal(double c, double s, int face) {
  const double sign = (face & 1) ? 1.0 : -1.0;
  switch (face >> 1) {
    case 0: return {sign * c, sign * s, 0};
    case 1: return {-sign * s, sign * c, 0};
    default: return {0, 0, sign};
  }
}

// Entry t into a capped vertical cylinder in (tmin, tmax), or kInf; `normal` set on a hit.
inline double hit_cylinder(const SynthCylinder& cy, V3 o, V3 d, double tmin, double tmax, V3& normal) {
  const double px = o.x - cy.center.x(), py = o.y - cy.center.y();
  const double r2 = cy.radius * cy.radius;
  const double top = cy.base + cy.height;
  double best = kInf;
  const double a = d.x * d.x + d.y * d.y;
  if (a > kTiny) {
    const double b = px * d.x + py * d.y, c = px * px + py * py - r2;
    const double disc = b * b - a * c;
    if (disc >= 0 && c > 0) {  // c > 0: the origin is outside the infinite cylinder
      const double t = (-b - std::sqrt(disc)) / a;
      const double z = o.z + t * d.z;
      if (t > tmin && t < tmax && z >= cy.base && z <= top) {
        best = t;
        normal = {(px + t * d.x) / cy.radius, (py + t * d.y) / cy.radius, 0};
      }
    }
  }
  if (std::abs(d.z) > kTiny) {
    const double zc = d.z < 0 ? top : cy.base;
    if ((d.z < 0 && o.z > top) || (d.z > 0 && o.z < cy.base)) {
      const double t = (zc - o.z) / d.z;
      const double x = px + t * d.x, y = py + t * d.y;
      if (t > tmin && t < tmax && t < best && x * x + y * y <= r2) {
        best = t;
        normal = {0, 0, d.z < 0 ? 1.0 : -1.0};
      }
    }
  }
  return best;
}

// Walks the object grid cells the ray crosses for t in [t0, t1]; visit(items_begin, items_end,
// t_cell_exit) returns true to stop.
template <class Visit>
void walk_grid(const SynthWorld::Index& g, V3 o, V3 d, double t0, double t1, Visit&& visit) {
  if (g.gnx == 0) return;
  const double gx1 = g.gx0 + g.gcell * static_cast<double>(g.gnx), gy1 = g.gy0 + g.gcell * static_cast<double>(g.gny);
  auto clip = [&](double oc, double dc, double lo, double hi) {
    if (std::abs(dc) < kTiny) {
      if (oc < lo || oc > hi) t1 = -kInf;
      return;
    }
    double ta = (lo - oc) / dc, tb = (hi - oc) / dc;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  };
  clip(o.x, d.x, g.gx0, gx1);
  clip(o.y, d.y, g.gy0, gy1);
  if (!(t0 < t1)) return;
  const double px = o.x + t0 * d.x, py = o.y + t0 * d.y;
  int64_t ix = std::clamp<int64_t>(static_cast<int64_t>(std::floor((px - g.gx0) / g.gcell)), 0, g.gnx - 1);
  int64_t iy = std::clamp<int64_t>(static_cast<int64_t>(std::floor((py - g.gy0) / g.gcell)), 0, g.gny - 1);
  const int64_t sx = d.x > 0 ? 1 : -1, sy = d.y > 0 ? 1 : -1;
  double tmx = kInf, tmy = kInf, tdx = kInf, tdy = kInf;
  if (std::abs(d.x) >= kTiny) {
    tmx = (g.gx0 + static_cast<double>(ix + (d.x > 0 ? 1 : 0)) * g.gcell - o.x) / d.x;
    tdx = g.gcell / std::abs(d.x);
  }
  if (std::abs(d.y) >= kTiny) {
    tmy = (g.gy0 + static_cast<double>(iy + (d.y > 0 ? 1 : 0)) * g.gcell - o.y) / d.y;
    tdy = g.gcell / std::abs(d.y);
  }
  while (true) {
    const double texit = std::min(tmx, tmy);
    const size_t cell = static_cast<size_t>(iy * g.gnx + ix);
    const uint32_t* begin = g.items.data() + g.offsets[cell];
    const uint32_t* end = g.items.data() + g.offsets[cell + 1];
    if (begin != end && visit(begin, end, std::min(texit, t1))) return;
    if (texit >= t1) return;
    if (tmx < tmy) {
      ix += sx;
      if (ix < 0 || ix >= g.gnx) return;
      tmx += tdx;
    } else {
      iy += sy;
      if (iy < 0 || iy >= g.gny) return;
      tmy += tdy;
    }
  }
}

enum class HitKind { kSky, kGround, kBox, kCylinder };
struct Hit {
  double t = kInf;
  HitKind kind = HitKind::kSky;
  uint32_t index = 0;
  int face = 0;
  V3 normal{0, 0, 1};
};

constexpr double kEps = 1e-6;

Hit trace(const SynthWorld& w, const SynthWorld::Index& g, V3 o, V3 d, double t_far) {
  Hit hit;
  hit.t = t_far;
  if (d.z < 0 && o.z > 0) {
    const double tg = -o.z / d.z;
    if (tg < hit.t) {
      hit.t = tg;
      hit.kind = HitKind::kGround;
      hit.normal = {0, 0, 1};
    }
  }
  double tlim = hit.t;
  if (d.z > 0) tlim = std::min(tlim, (g.zmax - o.z) / d.z);
  if (!(tlim > kEps)) return hit;
  const auto nb = static_cast<uint32_t>(w.boxes.size());
  walk_grid(g, o, d, kEps, tlim, [&](const uint32_t* it, const uint32_t* end, double texit) {
    for (; it != end; ++it) {
      const uint32_t id = *it;
      if (id < nb) {
        int face = 0;
        const double t = hit_box(w.boxes[id], g.box_cos[id], g.box_sin[id], o, d, kEps, hit.t, face);
        if (t < hit.t) {
          hit.t = t;
          hit.kind = HitKind::kBox;
          hit.index = id;
          hit.face = face;
        }
      } else {
        V3 n;
        const double t = hit_cylinder(w.cylinders[id - nb], o, d, kEps, hit.t, n);
        if (t < hit.t) {
          hit.t = t;
          hit.kind = HitKind::kCylinder;
          hit.index = id - nb;
          hit.normal = n;
        }
      }
    }
    return hit.kind != HitKind::kSky && hit.kind != HitKind::kGround && hit.t <= texit;
  });
  if (hit.kind == HitKind::kBox) {
    hit.normal = box_normal(g.box_cos[hit.index], g.box_sin[hit.index], hit.face);
  }
  return hit;
}

// True when anything blocks o + t·d for t in (0, tmax].
bool occluded(const SynthWorld& w, const SynthWorld::Index& g, V3 o, V3 d, double tmax) {
  bool blocked = false;
  const auto nb = static_cast<uint32_t>(w.boxes.size());
  walk_grid(g, o, d, kEps, tmax, [&](const uint32_t* it, const uint32_t* end, double) {
    for (; it != end; ++it) {
      const uint32_t id = *it;
      double t;
      if (id < nb) {
        int face;
        t = hit_box(w.boxes[id], g.box_cos[id], g.box_sin[id], o, d, kEps, tmax, face);
      } else {
        V3 n;
        t = hit_cylinder(w.cylinders[id - nb], o, d, kEps, tmax, n);
      }
      if (t < tmax) {
        blocked = true;
        return true;
      }
    }
    return false;
  });
  return blocked;
}

// ---- textures ----
const V3 kHorizon{0.80, 0.84, 0.88};
const V3 kZenith{0.33, 0.52, 0.82};

V3 sky_colour(const SynthWorld& w, V3 o, V3 d, double pixel_angle) {
  const double len = norm(d);
  const V3 dn = d * (1.0 / len);
  const double e = dn.z;
  V3 c = lerp(kHorizon, kZenith, std::pow(std::max(e, 0.0), 0.6));
  if (e > 0.02) {  // clouds on a plane 900 m up
    const double t = (900.0 - o.z) / d.z;
    const double x = o.x + t * d.x, y = o.y + t * d.y;
    const double dist = t * len;
    const double footprint = dist * pixel_angle / std::max(e, 0.05);
    const double n = fbm(x, y, w.texture_seed ^ 0xC10D, 900.0, 5, footprint);
    const double cover = std::clamp((n + 0.05) * 2.2, 0.0, 1.0);
    c = lerp(c, V3{0.93, 0.93, 0.94}, cover * std::clamp(e * 6, 0.0, 1.0) * 0.85);
  }
  const double sun = std::max(0.0, dot(dn, v3(w.sun_direction)));
  c = c + V3{1.0, 0.95, 0.8} * (0.25 * std::pow(sun, 64.0));
  return c;
}

// Lot: grass and dirt.
V3 lot_albedo(const SynthWorld& w, double x, double y, double footprint) {
  const double patch = fbm(x, y, w.texture_seed ^ 0x107, 12.0, 3, footprint);
  const double detail = fbm(x, y, w.texture_seed ^ 0x108, 1.6, 5, footprint);
  const V3 grass{0.30, 0.40, 0.19}, dirt{0.47, 0.41, 0.32};
  const V3 base = lerp(grass, dirt, std::clamp(0.5 + 1.4 * patch, 0.0, 1.0));
  return base * (1.0 + 0.35 * detail);
}

V3 asphalt(const SynthWorld& w, double x, double y, double footprint) {
  const double patch = fbm(x, y, w.texture_seed ^ 0xA5, 14.0, 2, footprint);
  const double detail = fbm(x, y, w.texture_seed ^ 0xA6, 1.2, 4, footprint);
  const double grain = fbm(x, y, w.texture_seed ^ 0xA7, 0.16, 2, footprint);
  return V3{0.31, 0.31, 0.32} * (1.0 + 0.25 * patch + 0.3 * detail + 0.22 * grain);
}

V3 ground_albedo(const SynthWorld& w, double x, double y, double footprint) {
  double s = 0, d = 0;
  if (!w.road_coordinates({x, y}, s, d)) return lot_albedo(w, x, y, footprint);
  const SynthRoad& r = w.road;
  const double ad = std::abs(d);
  const double half = r.half_width();
  const V3 white{0.86, 0.86, 0.84}, yellow{0.85, 0.70, 0.22};
  const double wear = 0.75 + 0.25 * value_noise(x / 0.7, y / 0.7, w.texture_seed ^ 0x3A);
  if (ad < half) {
    V3 c = asphalt(w, x, y, footprint);
    // centre: double yellow; between same-direction lanes: dashed white; edges: solid white
    if (ad >= 0.07 && ad <= 0.2) return lerp(c, yellow, wear);
    for (int64_t k = 1; k < r.lanes_per_side; ++k) {
      const double lane_line = static_cast<double>(k) * r.lane_width;
      const double phase = s / 9.0 - std::floor(s / 9.0);
      if (std::abs(ad - lane_line) <= 0.075 && phase < 1.0 / 3.0) return lerp(c, white, wear);
    }
    if (ad >= half - 0.35 && ad <= half - 0.2) return lerp(c, white, wear);
    return c;
  }
  if (ad < half + r.parking_width) {
    V3 c = asphalt(w, x, y, footprint) * 0.93;
    const double bay = s / 6.0 - std::floor(s / 6.0);
    if (bay < 0.02) return lerp(c, white, wear * 0.9);
    return c;
  }
  if (ad < half + r.parking_width + r.kerb_width) {
    return V3{0.62, 0.61, 0.58} * (1.0 + 0.1 * fbm(x, y, w.texture_seed ^ 0xCB, 0.5, 3, footprint));
  }
  if (ad < r.outer()) {  // paving slabs of 0.8 m
    const double a = s / 0.8, b = (ad - (half + r.parking_width + r.kerb_width)) / 0.8;
    const double fa = a - std::floor(a), fb = b - std::floor(b);
    const double slab = unit01(hash2(static_cast<int64_t>(std::floor(a)), static_cast<int64_t>(std::floor(b)) * 2 + (d > 0),
                                     w.texture_seed ^ 0x51AB));
    const double joint_w = std::max(0.04, footprint / 0.8);
    const bool joint = (fa < joint_w || fb < joint_w) && footprint < 0.3;
    const V3 c = V3{0.58, 0.56, 0.53} * (0.9 + 0.16 * slab + 0.08 * fbm(x, y, w.texture_seed ^ 0x51, 0.4, 3, footprint));
    return joint ? c * 0.7 : c;
  }
  return lot_albedo(w, x, y, footprint);
}

V3 building_albedo(const SynthWorld& w, const SynthBox& b, int face, double lx, double ly, double lz, double footprint) {
  if (face == 5 || face == 4) {  // roof
    return V3{0.33, 0.32, 0.31} * (1.0 + 0.2 * fbm(lx, ly, b.variant ^ 0xF00F, 3.0, 3, footprint));
  }
  const uint64_t v = b.variant;
  const double a = (face >> 1) == 0 ? ly + b.half_width : lx + b.half_length;
  const double floor_h = 2.9 + 0.9 * unit01(mix64(v + 1));
  const double bay = 2.0 + 1.8 * unit01(mix64(v + 2));
  const double wx = 0.35 + 0.35 * unit01(mix64(v + 3));
  const double wy = 0.40 + 0.30 * unit01(mix64(v + 4));
  const V3 wall = v3(b.albedo) * (1.0 + 0.14 * fbm(a, lz, v ^ 0xBEEF, 4.0, 4, footprint));
  if (lz > b.height - 0.7) return wall * 0.85;  // parapet
  const double col = std::floor(a / bay), row = std::floor(lz / floor_h);
  const double fa = a / bay - col, fz = lz / floor_h - row;
  const bool shop = row == 0 && unit01(mix64(v + 5)) < 0.6;
  const double hx = (shop ? 0.85 : wx) * 0.5, hy = (shop ? 0.65 : wy) * 0.5;
  const double cz = shop ? 0.45 : 0.55;
  if (fz < 0.05) return wall * 0.78;  // floor band
  if (std::abs(fa - 0.5) < hx && std::abs(fz - cz) < hy && footprint < 1.5) {
    const double frame = 0.07;
    if (std::abs(fa - 0.5) * bay > hx * bay - frame || std::abs(fz - cz) * floor_h > hy * floor_h - frame) {
      return grey(0.72);
    }
    const double glint = unit01(hash2(static_cast<int64_t>(col) * 8 + face, static_cast<int64_t>(row), v));
    const double lit = glint > 0.9 ? 0.35 : 0.0;
    return V3{0.10, 0.13, 0.18} + V3{0.22, 0.26, 0.30} * (glint * 0.8) + V3{0.9, 0.75, 0.4} * lit;
  }
  return wall;
}

V3 box_albedo(const SynthWorld& w, const SynthBox& b, double c, double s, int face, V3 p, double footprint) {
  const double px = p.x - b.center.x(), py = p.y - b.center.y();
  const double lx = c * px + s * py, ly = -s * px + c * py, lz = p.z - b.base;
  switch (b.material) {
    case SynthMaterial::kBuilding: return building_albedo(w, b, face, lx, ly, lz, footprint);
    case SynthMaterial::kCarBody: {
      V3 col = v3(b.albedo);
      if (lz < 0.3 * b.height) col = col * 0.55;  // bumper / sill
      if ((face >> 1) == 0 && lz > 0.45 * b.height && lz < 0.7 * b.height && std::abs(ly) > b.half_width - 0.4) {
        col = face == 1 ? V3{0.95, 0.92, 0.8} : V3{0.7, 0.08, 0.06};  // head / tail lights
      }
      return col;
    }
    case SynthMaterial::kCarCabin: {
      if (face == 5) return v3(b.albedo);
      const double g = 0.08 + 0.1 * std::clamp(lz / b.height, 0.0, 1.0);
      return V3{g, g * 1.1, g * 1.3};
    }
    case SynthMaterial::kCanopy:
      return v3(b.albedo) * (0.7 + 0.6 * std::clamp(0.5 + fbm(lx + lz, ly - lz, b.variant, 0.9, 4, footprint), 0.0, 1.0));
    default: return v3(b.albedo) * (1.0 + 0.12 * fbm(lx + ly, lz, b.variant, 0.8, 3, footprint));
  }
}

V3 cylinder_albedo(const SynthCylinder& cy, V3 p, V3 n, double footprint) {
  const double px = p.x - cy.center.x(), py = p.y - cy.center.y();
  const double arc = std::atan2(py, px) * cy.radius;
  switch (cy.material) {
    case SynthMaterial::kTrunk:
      return v3(cy.albedo) * (0.75 + 0.5 * value_noise(arc / 0.06, p.z / 0.5, cy.variant));
    case SynthMaterial::kCanopy: {
      const double u = n.z != 0 ? px + py : arc, vv = n.z != 0 ? px - py : p.z;
      return v3(cy.albedo) * (0.7 + 0.6 * std::clamp(0.5 + fbm(u, vv, cy.variant, 0.9, 4, footprint), 0.0, 1.0));
    }
    default: return v3(cy.albedo) * (1.0 + 0.06 * value_noise(arc / 0.05, p.z / 0.3, cy.variant));
  }
}

// Colour of one camera ray.
V3 shade(const SynthWorld& w, const SynthWorld::Index& g, V3 o, V3 d, const Hit& hit, double pixel_angle, bool shadows) {
  if (hit.kind == HitKind::kSky) return sky_colour(w, o, d, pixel_angle);
  const double len = norm(d);
  const double dist = hit.t * len;
  const V3 p = o + d * hit.t;
  const double cosi = std::abs(dot(hit.normal, d)) / len;
  const double footprint = std::max(1e-4, dist * pixel_angle / std::max(cosi, 0.08));
  V3 albedo;
  switch (hit.kind) {
    case HitKind::kGround: albedo = ground_albedo(w, p.x, p.y, footprint); break;
    case HitKind::kBox: {
      const SynthBox& b = w.boxes[hit.index];
      albedo = box_albedo(w, b, g.box_cos[hit.index], g.box_sin[hit.index], hit.face, p, footprint);
      break;
    }
    default: albedo = cylinder_albedo(w.cylinders[hit.index], p, hit.normal, footprint); break;
  }
  const V3 sun = v3(w.sun_direction);
  double lambert = std::max(0.0, dot(hit.normal, sun));
  if (lambert > 0 && shadows && g.gnx > 0) {
    const V3 q = p + hit.normal * (1e-4 * (1.0 + dist));
    const double tmax = sun.z > 1e-6 ? std::max(0.0, (g.zmax - q.z) / sun.z) : 1e4;
    if (tmax > 0 && occluded(w, g, q, sun, tmax)) lambert = 0;
  }
  const double light = 0.40 + 0.08 * hit.normal.z + 0.62 * lambert;
  V3 c = albedo * light;
  const double fog = 1.0 - std::exp(-dist / w.fog_distance);
  return lerp(c, kHorizon, fog);
}

inline uint8_t to_byte(double v) {
  if (!(v > 0)) return 0;
  if (v >= 1) return 255;
  return static_cast<uint8_t>(v * 255.0 + 0.5);
}

int resolve_threads(int threads) { return threads > 0 ? threads : std::max(1, at::get_num_threads()); }

}  // namespace

// ---- SynthWorld -------------------------------------------------------------------------------

void SynthWorld::build() {
  auto index = std::make_shared<Index>();
  // Road raster.
  const auto& path = road.path;
  if (path.size() >= 2) {
    const double reach = road.outer() + std::abs(road.path_offset) + 2.0;
    double x0 = kInf, y0 = kInf, x1 = -kInf, y1 = -kInf;
    for (const auto& p : path) {
      x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y()), x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
    }
    Index& r = *index;
    r.rx0 = std::floor(x0 - reach - 1), r.ry0 = std::floor(y0 - reach - 1);
    r.rnx = static_cast<int64_t>(std::ceil((x1 + reach + 1 - r.rx0) / r.rcell));
    r.rny = static_cast<int64_t>(std::ceil((y1 + reach + 1 - r.ry0) / r.rcell));
    r.raster.assign(static_cast<size_t>(r.rnx * r.rny), -1);
    std::vector<float> best(r.raster.size(), std::numeric_limits<float>::infinity());
    for (size_t i = 0; i + 1 < path.size(); ++i) {
      const Eigen::Vector2d a = path[i], ab = path[i + 1] - path[i];
      const double len2 = std::max(ab.squaredNorm(), 1e-12);
      const int64_t cx0 = std::max<int64_t>(0, static_cast<int64_t>((std::min(a.x(), a.x() + ab.x()) - reach - r.rx0) / r.rcell));
      const int64_t cx1 = std::min<int64_t>(r.rnx - 1, static_cast<int64_t>((std::max(a.x(), a.x() + ab.x()) + reach - r.rx0) / r.rcell));
      const int64_t cy0 = std::max<int64_t>(0, static_cast<int64_t>((std::min(a.y(), a.y() + ab.y()) - reach - r.ry0) / r.rcell));
      const int64_t cy1 = std::min<int64_t>(r.rny - 1, static_cast<int64_t>((std::max(a.y(), a.y() + ab.y()) + reach - r.ry0) / r.rcell));
      for (int64_t cy = cy0; cy <= cy1; ++cy) {
        for (int64_t cx = cx0; cx <= cx1; ++cx) {
          const Eigen::Vector2d q(r.rx0 + (static_cast<double>(cx) + 0.5) * r.rcell, r.ry0 + (static_cast<double>(cy) + 0.5) * r.rcell);
          const double lambda = std::clamp((q - a).dot(ab) / len2, 0.0, 1.0);
          const auto dist2 = static_cast<float>((q - a - lambda * ab).squaredNorm());
          const size_t cell = static_cast<size_t>(cy * r.rnx + cx);
          if (dist2 < best[cell] && dist2 <= reach * reach) {
            best[cell] = dist2;
            r.raster[cell] = static_cast<int32_t>(i);
          }
        }
      }
    }
  }
  // Object grid.
  Index& g = *index;
  const size_t nb = boxes.size(), nc = cylinders.size();
  g.box_cos.resize(nb);
  g.box_sin.resize(nb);
  std::vector<std::array<double, 4>> aabb;  // x0 y0 x1 y1
  aabb.reserve(nb + nc);
  for (size_t i = 0; i < nb; ++i) {
    const auto& b = boxes[i];
    g.box_cos[i] = std::cos(b.yaw);
    g.box_sin[i] = std::sin(b.yaw);
    const double ex = std::abs(g.box_cos[i]) * b.half_length + std::abs(g.box_sin[i]) * b.half_width;
    const double ey = std::abs(g.box_sin[i]) * b.half_length + std::abs(g.box_cos[i]) * b.half_width;
    aabb.push_back({b.center.x() - ex, b.center.y() - ey, b.center.x() + ex, b.center.y() + ey});
    g.zmax = std::max(g.zmax, b.base + b.height);
  }
  for (const auto& c : cylinders) {
    aabb.push_back({c.center.x() - c.radius, c.center.y() - c.radius, c.center.x() + c.radius, c.center.y() + c.radius});
    g.zmax = std::max(g.zmax, c.base + c.height);
  }
  g.zmax += 1e-6;
  if (!aabb.empty()) {
    double x0 = kInf, y0 = kInf, x1 = -kInf, y1 = -kInf;
    for (const auto& a : aabb) x0 = std::min(x0, a[0]), y0 = std::min(y0, a[1]), x1 = std::max(x1, a[2]), y1 = std::max(y1, a[3]);
    g.gx0 = x0 - 0.5, g.gy0 = y0 - 0.5;
    g.gnx = std::max<int64_t>(1, static_cast<int64_t>(std::ceil((x1 + 0.5 - g.gx0) / g.gcell)));
    g.gny = std::max<int64_t>(1, static_cast<int64_t>(std::ceil((y1 + 0.5 - g.gy0) / g.gcell)));
    std::vector<uint32_t> counts(static_cast<size_t>(g.gnx * g.gny) + 1, 0);
    auto cells_of = [&](const std::array<double, 4>& a, auto&& fn) {
      const int64_t cx0 = std::clamp<int64_t>(static_cast<int64_t>(std::floor((a[0] - g.gx0) / g.gcell)), 0, g.gnx - 1);
      const int64_t cx1 = std::clamp<int64_t>(static_cast<int64_t>(std::floor((a[2] - g.gx0) / g.gcell)), 0, g.gnx - 1);
      const int64_t cy0 = std::clamp<int64_t>(static_cast<int64_t>(std::floor((a[1] - g.gy0) / g.gcell)), 0, g.gny - 1);
      const int64_t cy1 = std::clamp<int64_t>(static_cast<int64_t>(std::floor((a[3] - g.gy0) / g.gcell)), 0, g.gny - 1);
      for (int64_t cy = cy0; cy <= cy1; ++cy)
        for (int64_t cx = cx0; cx <= cx1; ++cx) fn(static_cast<size_t>(cy * g.gnx + cx));
    };
    for (const auto& a : aabb) cells_of(a, [&](size_t cell) { ++counts[cell + 1]; });
    g.offsets.assign(counts.size(), 0);
    for (size_t i = 1; i < counts.size(); ++i) g.offsets[i] = g.offsets[i - 1] + counts[i];
    g.items.resize(g.offsets.back());
    std::vector<uint32_t> fill(g.offsets.begin(), g.offsets.end() - 1);
    for (size_t id = 0; id < aabb.size(); ++id) cells_of(aabb[id], [&](size_t cell) { g.items[fill[cell]++] = static_cast<uint32_t>(id); });
  }
  index_ = std::move(index);
}

bool SynthWorld::road_coordinates(const Eigen::Vector2d& xy, double& along, double& lateral) const {
  TRIG_CHECK(index_ != nullptr, "", "synth world", "build() was not called");
  const Index& r = *index_;
  if (r.raster.empty()) return false;
  const double fx = std::floor((xy.x() - r.rx0) / r.rcell), fy = std::floor((xy.y() - r.ry0) / r.rcell);
  if (fx < 0 || fy < 0 || fx >= static_cast<double>(r.rnx) || fy >= static_cast<double>(r.rny)) return false;
  const int32_t i0 = r.raster[static_cast<size_t>(static_cast<int64_t>(fy) * r.rnx + static_cast<int64_t>(fx))];
  if (i0 < 0) return false;
  const auto& path = road.path;
  const int64_t last = static_cast<int64_t>(path.size()) - 2;
  double best = kInf;
  for (int64_t i = std::max<int64_t>(0, i0 - 3); i <= std::min<int64_t>(last, i0 + 3); ++i) {
    const Eigen::Vector2d a = path[static_cast<size_t>(i)];
    const Eigen::Vector2d ab = path[static_cast<size_t>(i) + 1] - a;
    const double len2 = std::max(ab.squaredNorm(), 1e-12);
    const Eigen::Vector2d aq = xy - a;
    const double lambda = std::clamp(aq.dot(ab) / len2, 0.0, 1.0);
    const double dist2 = (aq - lambda * ab).squaredNorm();
    if (dist2 < best) {
      best = dist2;
      along = road.path_start + (static_cast<double>(i) + lambda) * road.path_step;
      lateral = (ab.x() * aq.y() - ab.y() * aq.x()) / std::sqrt(len2) + road.path_offset;
    }
  }
  return std::abs(lateral) <= road.outer() + 1.0;
}

// ---- rendering --------------------------------------------------------------------------------

RenderedView render_view(const SynthWorld& world, const CameraInfo& camera, const Eigen::Matrix4d& world_from_cam,
                         const RenderOptions& options) {
  TRIG_CHECK(world.built(), "", "synth world", "build() was not called before render_view");
  TRIG_CHECK(camera.width > 0 && camera.height > 0, "", camera.name, "camera size must be positive, got ", camera.width,
             "x", camera.height);
  TRIG_CHECK(geometry::is_rigid(world_from_cam), "", camera.name, "world_from_cam is not a rigid transform");
  const SynthWorld::Index& g = *world.index();
  const int64_t width = camera.width, height = camera.height;
  const double fx = camera.K(0, 0), fy = camera.K(1, 1), cx = camera.K(0, 2), cy = camera.K(1, 2);
  TRIG_CHECK(fx > 0 && fy > 0, "", camera.name, "focal lengths must be positive");
  const Eigen::Matrix3d R = world_from_cam.block<3, 3>(0, 0);
  const V3 o{world_from_cam(0, 3), world_from_cam(1, 3), world_from_cam(2, 3)};
  const double pixel_angle = 1.0 / std::sqrt(fx * fy);
  const double t_far = std::max(2.5 * options.max_depth, 300.0);

  at::Tensor image = at::empty({3, height, width}, at::kByte);
  at::Tensor depth = at::empty({height, width}, at::kFloat);
  uint8_t* img = image.data_ptr<uint8_t>();
  float* dep = depth.data_ptr<float>();
  const size_t plane = static_cast<size_t>(width * height);

  std::atomic<int64_t> next_row{0};
  auto worker = [&] {
    for (int64_t v; (v = next_row.fetch_add(1)) < height;) {
      const double yc = (static_cast<double>(v) - cy) / fy;
      for (int64_t u = 0; u < width; ++u) {
        const double xc = (static_cast<double>(u) - cx) / fx;
        // World direction of the camera ray (xc, yc, 1): its parameter t is the camera z.
        const V3 d{R(0, 0) * xc + R(0, 1) * yc + R(0, 2), R(1, 0) * xc + R(1, 1) * yc + R(1, 2),
                   R(2, 0) * xc + R(2, 1) * yc + R(2, 2)};
        const Hit hit = trace(world, g, o, d, t_far);
        const V3 c = shade(world, g, o, d, hit, pixel_angle, options.shadows);
        const size_t at = static_cast<size_t>(v * width + u);
        img[at] = to_byte(c.x);
        img[plane + at] = to_byte(c.y);
        img[2 * plane + at] = to_byte(c.z);
        dep[at] = (hit.kind != HitKind::kSky && hit.t <= options.max_depth) ? static_cast<float>(hit.t) : 0.f;
      }
    }
  };
  const int n = std::min<int>(resolve_threads(options.threads), static_cast<int>(height));
  if (n <= 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    pool.reserve(static_cast<size_t>(n - 1));
    for (int i = 1; i < n; ++i) pool.emplace_back(worker);
    worker();
    for (auto& t : pool) t.join();
  }
  return {image, depth};
}

// ---- options ------------------------------------------------------------------------------------

void SynthOptions::check() const {
  TRIG_CHECK(scenes >= 0, "", "scenes", "must be >= 0, got ", scenes);
  TRIG_CHECK(first_scene >= 0, "", "first_scene", "must be >= 0, got ", first_scene);
  TRIG_CHECK(frames >= 1 && frames <= 100000, "", "frames", "must be in [1, 100000], got ", frames);
  TRIG_CHECK(cameras >= 1 && cameras <= 64, "", "cameras", "must be in [1, 64], got ", cameras);
  TRIG_CHECK(width >= 8 && width <= 8192, "", "width", "must be in [8, 8192], got ", width);
  TRIG_CHECK(height >= 8 && height <= 8192, "", "height", "must be in [8, 8192], got ", height);
  TRIG_CHECK(seed >= 0, "", "seed", "must be >= 0, got ", seed);
  TRIG_CHECK(fps > 0 && fps <= 1000, "", "fps", "must be in (0, 1000], got ", fps);
  TRIG_CHECK(min_speed >= 0 && min_speed <= max_speed && max_speed <= 60, "", "min_speed",
             "need 0 <= min_speed <= max_speed <= 60 m/s, got ", min_speed, " and ", max_speed);
  TRIG_CHECK(hfov_deg > 1 && hfov_deg < 170, "", "hfov_deg", "must be in (1, 170) degrees, got ", hfov_deg);
  TRIG_CHECK(max_depth > 1 && max_depth <= 255, "", "max_depth",
             "must be in (1, 255] m (16-bit depth PNGs hold up to 255.99 m), got ", max_depth);
  TRIG_CHECK(image_format == "png" || image_format == "jpg", "", "image_format", "must be png or jpg, got '",
             image_format, "'");
}

std::string synth_scene_name(const SynthOptions& options, int64_t scene_index) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "synth-s%lld-%04lld", static_cast<long long>(options.seed),
                static_cast<long long>(scene_index));
  return buf;
}

// ---- rig ------------------------------------------------------------------------------------------

namespace {

struct Mount {
  std::string name;
  double yaw_deg;
};

std::vector<Mount> rig_mounts(int64_t cameras) {
  if (cameras == 6) {
    return {{"CAM_FRONT", 0},   {"CAM_FRONT_RIGHT", -55}, {"CAM_FRONT_LEFT", 55},
            {"CAM_BACK", 180},  {"CAM_BACK_RIGHT", -110}, {"CAM_BACK_LEFT", 110}};
  }
  std::vector<Mount> out;
  for (int64_t c = 0; c < cameras; ++c) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "CAM_%02lld", static_cast<long long>(c));
    double yaw = -360.0 * static_cast<double>(c) / static_cast<double>(cameras);
    if (yaw <= -180.0) yaw += 360.0;
    out.push_back({buf, yaw});
  }
  return out;
}

// ego_from_cam for a level camera looking along `yaw` (rad) with extra pitch (down positive) and roll.
Eigen::Matrix4d mount_pose(double yaw, double pitch, double roll, const Eigen::Vector3d& position) {
  // Base: camera z = forward (cos yaw, sin yaw, 0), x = right (sin yaw, −cos yaw, 0), y = down.
  Eigen::Matrix3d base;
  base.col(0) = Eigen::Vector3d(std::sin(yaw), -std::cos(yaw), 0);
  base.col(1) = Eigen::Vector3d(0, 0, -1);
  base.col(2) = Eigen::Vector3d(std::cos(yaw), std::sin(yaw), 0);
  // Pitch about camera x (down positive: z tilts towards +y), roll about camera z.
  const Eigen::Matrix3d pitch_m = Eigen::AngleAxisd(-pitch, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Matrix3d roll_m = Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = base * pitch_m * roll_m;
  m.block<3, 1>(0, 3) = position;
  return m;
}

std::vector<CameraInfo> make_rig(const SynthOptions& options, Rng* jitter) {
  const double f = 0.5 * static_cast<double>(options.width) / std::tan(0.5 * options.hfov_deg * kPi / 180.0);
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  K(0, 0) = f, K(1, 1) = f;
  K(0, 2) = 0.5 * static_cast<double>(options.width), K(1, 2) = 0.5 * static_cast<double>(options.height);
  std::vector<CameraInfo> rig;
  for (const auto& m : rig_mounts(options.cameras)) {
    const double yaw = m.yaw_deg * kPi / 180.0;
    Eigen::Vector3d pos(0.9 + 0.8 * std::cos(yaw), 0.5 * std::sin(yaw), 1.5 + 0.05 * std::cos(yaw));
    double dyaw = 0, pitch = 0, roll = 0;
    if (jitter != nullptr) {
      const double deg = kPi / 180.0;
      dyaw = jitter->uniform(-1.5, 1.5) * deg;
      pitch = jitter->uniform(-1.5, 1.5) * deg;
      roll = jitter->uniform(-0.5, 0.5) * deg;
      pos += Eigen::Vector3d(jitter->uniform(-0.03, 0.03), jitter->uniform(-0.03, 0.03), jitter->uniform(-0.03, 0.03));
    }
    CameraInfo cam;
    cam.name = m.name;
    cam.width = options.width;
    cam.height = options.height;
    cam.K = K;
    cam.ego_from_cam = mount_pose(yaw + dyaw, pitch, roll, pos);
    rig.push_back(std::move(cam));
  }
  return rig;
}

// ---- path ----
struct PathModel {
  double psi0 = 0;
  std::array<double, 2> amp{}, wavelength{}, phase{};
  double heading(double s) const {
    double h = psi0;
    for (size_t k = 0; k < amp.size(); ++k) h += amp[k] * std::sin(2 * kPi * s / wavelength[k] + phase[k]);
    return h;
  }
  std::vector<Eigen::Vector2d> points;
  double start = 0, step = 1;
  Eigen::Vector2d dir(double psi) const { return {std::cos(psi), std::sin(psi)}; }
  Eigen::Vector2d position(double s) const {
    const int64_t n = static_cast<int64_t>(points.size());
    const int64_t i = std::clamp<int64_t>(static_cast<int64_t>(std::floor((s - start) / step)), 0, n - 2);
    const double si = start + static_cast<double>(i) * step;
    return points[static_cast<size_t>(i)] + (s - si) * dir(heading(0.5 * (si + s)));
  }
  Eigen::Vector2d normal(double s) const {  // left
    const double psi = heading(s);
    return {-std::sin(psi), std::cos(psi)};
  }
};

// Speed v(t) = v0 + A·sin(ω t + φ) and its integral (arc length).
struct SpeedModel {
  double v0 = 10, amp = 0, omega = 1, phase = 0;
  double speed(double t) const { return v0 + amp * std::sin(omega * t + phase); }
  double distance(double t) const { return v0 * t - amp / omega * (std::cos(omega * t + phase) - std::cos(phase)); }
};

const std::array<V3, 8> kBuildingColours = {V3{0.78, 0.74, 0.66}, V3{0.62, 0.36, 0.28}, V3{0.55, 0.55, 0.56},
                                            V3{0.85, 0.83, 0.78}, V3{0.42, 0.46, 0.52}, V3{0.70, 0.58, 0.42},
                                            V3{0.50, 0.30, 0.25}, V3{0.66, 0.70, 0.62}};
const std::array<V3, 9> kCarColours = {V3{0.86, 0.86, 0.86}, V3{0.08, 0.08, 0.09}, V3{0.62, 0.63, 0.65},
                                       V3{0.35, 0.36, 0.38}, V3{0.62, 0.08, 0.07}, V3{0.12, 0.22, 0.50},
                                       V3{0.10, 0.28, 0.16}, V3{0.70, 0.62, 0.48}, V3{0.85, 0.70, 0.10}};

Eigen::Vector3d jitter_colour(Rng& rng, V3 c, double amount) {
  const double k = 1.0 + rng.uniform(-amount, amount);
  return Eigen::Vector3d(std::clamp(c.x * k + rng.uniform(-0.02, 0.02), 0.0, 1.0),
                         std::clamp(c.y * k + rng.uniform(-0.02, 0.02), 0.0, 1.0),
                         std::clamp(c.z * k + rng.uniform(-0.02, 0.02), 0.0, 1.0));
}

// Samples of a box footprint (corners, edges every <= 1.5 m, centre).
std::vector<Eigen::Vector2d> footprint_samples(const SynthBox& b) {
  const double c = std::cos(b.yaw), s = std::sin(b.yaw);
  const int nl = std::max(1, static_cast<int>(std::ceil(2 * b.half_length / 1.5)));
  const int nw = std::max(1, static_cast<int>(std::ceil(2 * b.half_width / 1.5)));
  std::vector<Eigen::Vector2d> out;
  for (int i = 0; i <= nl; ++i) {
    for (int j = 0; j <= nw; ++j) {
      if (i != 0 && i != nl && j != 0 && j != nw) continue;
      const double lx = -b.half_length + 2 * b.half_length * i / nl, ly = -b.half_width + 2 * b.half_width * j / nw;
      out.emplace_back(b.center.x() + c * lx - s * ly, b.center.y() + s * lx + c * ly);
    }
  }
  out.push_back(b.center);
  return out;
}

// True when every footprint sample in the road band has side·d >= min_d (side +1 = left of the road
// centre, −1 = right) — keeps objects off the lanes (and on their side of the road).
bool footprint_clear(const SynthWorld& w, const std::vector<Eigen::Vector2d>& samples, int side, double min_d) {
  for (const auto& q : samples) {
    double s = 0, d = 0;
    if (w.road_coordinates(q, s, d) && side * d < min_d) return false;
  }
  return true;
}

}  // namespace

std::vector<CameraInfo> synth_rig(const SynthOptions& options) {
  options.check();
  return make_rig(options, nullptr);
}

// ---- scene generation ---------------------------------------------------------------------------

SynthScene generate_scene(const SynthOptions& options, int64_t scene_index) {
  options.check();
  TRIG_CHECK(scene_index >= 0, "", "scene_index", "must be >= 0, got ", scene_index);
  Rng rng(mix64(mix64(static_cast<uint64_t>(options.seed) ^ 0x7472696753594E54ull) + static_cast<uint64_t>(scene_index)));
  SynthScene scene;
  SynthWorld& world = scene.world;
  world.texture_seed = rng.bits();

  // Rig (jitter drawn first so that it does not depend on the scene contents).
  Rng rig_rng(rng.bits());
  scene.info.dataset = "synthetic";
  scene.info.scene = synth_scene_name(options, scene_index);
  scene.info.cameras = make_rig(options, options.rig_jitter ? &rig_rng : nullptr);

  // Ego motion.
  SpeedModel speed;
  const double span = options.max_speed - options.min_speed;
  speed.amp = rng.uniform(0, std::min(1.5, 0.5 * span));
  speed.v0 = rng.uniform(options.min_speed + speed.amp, options.max_speed - speed.amp);
  speed.omega = 2 * kPi / rng.uniform(6.0, 20.0);
  speed.phase = rng.uniform(0, 2 * kPi);
  const double dt = 1.0 / options.fps;
  const double duration = dt * static_cast<double>(options.frames - 1);
  const double travel = speed.distance(duration);

  // Path: heading = ψ0 + Σ a_k sin(2π s/λ_k + φ_k), curvature amplitudes κ_k = a_k·2π/λ_k <= 0.01.
  PathModel path;
  path.psi0 = rng.uniform(-kPi, kPi);
  const bool gentle = rng.chance(0.25);
  for (size_t k = 0; k < 2; ++k) {
    path.wavelength[k] = rng.uniform(120.0, 400.0);
    const double kappa = rng.uniform(0.001, 0.010) * (gentle ? 0.25 : 1.0);
    path.amp[k] = kappa * path.wavelength[k] / (2 * kPi);
    path.phase[k] = rng.uniform(0, 2 * kPi);
  }
  const double margin = 200.0;
  path.step = 1.0;
  path.start = -margin;
  const auto n_back = static_cast<int64_t>(margin);
  const auto n_points = n_back + static_cast<int64_t>(std::ceil(travel + margin)) + 1;
  path.points.assign(static_cast<size_t>(n_points), Eigen::Vector2d::Zero());
  const Eigen::Vector2d origin(rng.uniform(-300, 300), rng.uniform(-300, 300));
  path.points[static_cast<size_t>(n_back)] = origin;
  for (int64_t i = n_back; i + 1 < n_points; ++i) {
    const double si = path.start + static_cast<double>(i) * path.step;
    path.points[static_cast<size_t>(i + 1)] = path.points[static_cast<size_t>(i)] + path.step * path.dir(path.heading(si + 0.5 * path.step));
  }
  for (int64_t i = n_back; i > 0; --i) {
    const double si = path.start + static_cast<double>(i) * path.step;
    path.points[static_cast<size_t>(i - 1)] = path.points[static_cast<size_t>(i)] - path.step * path.dir(path.heading(si - 0.5 * path.step));
  }
  const double s_lo = path.start + 5.0;
  const double s_hi = path.start + path.step * static_cast<double>(n_points - 1) - 5.0;

  // Road cross-section.
  SynthRoad& road = world.road;
  road.path = path.points;
  road.path_start = path.start;
  road.path_step = path.step;
  road.lanes_per_side = rng.chance(0.45) ? 2 : 1;
  road.lane_width = rng.uniform(3.2, 3.75);
  road.parking_width = rng.chance(0.6) ? rng.uniform(2.0, 2.5) : 0.0;
  road.kerb_width = 0.3;
  road.pavement_width = rng.uniform(2.2, 4.5);
  const int64_t ego_lane = rng.integer(0, road.lanes_per_side - 1);
  road.path_offset = -(static_cast<double>(ego_lane) + 0.5) * road.lane_width;
  world.build();  // the raster, for the clearance checks below

  const double half = road.half_width();
  const double kerb_out = half + road.parking_width + road.kerb_width;
  const double outer = road.outer();
  auto place = [&](double s, double d) -> Eigen::Vector2d { return path.position(s) + (d - road.path_offset) * path.normal(s); };

  // Lighting and atmosphere.
  const double sun_az = rng.uniform(0, 2 * kPi), sun_el = rng.uniform(25.0, 65.0) * kPi / 180.0;
  world.sun_direction = Eigen::Vector3d(std::cos(sun_el) * std::cos(sun_az), std::cos(sun_el) * std::sin(sun_az), std::sin(sun_el));
  world.fog_distance = rng.uniform(250.0, 500.0);

  const double density = rng.uniform(0.45, 1.0);
  const double tall = rng.uniform(0.0, 0.5);
  const bool street_trees = rng.chance(0.4);

  auto add_tree = [&](const Eigen::Vector2d& at, double side, double min_d) {
    SynthCylinder trunk;
    trunk.center = at;
    trunk.radius = rng.uniform(0.15, 0.28);
    trunk.height = rng.uniform(2.2, 3.5);
    trunk.albedo = jitter_colour(rng, V3{0.36, 0.27, 0.18}, 0.15);
    trunk.material = SynthMaterial::kTrunk;
    trunk.variant = rng.bits();
    SynthCylinder crown;
    crown.center = at;
    crown.radius = rng.uniform(1.2, 2.4);
    crown.base = trunk.height - 0.3;
    crown.height = rng.uniform(1.8, 3.5);
    crown.albedo = jitter_colour(rng, V3{0.20, 0.34, 0.12}, 0.2);
    crown.material = SynthMaterial::kCanopy;
    crown.variant = rng.bits();
    std::vector<Eigen::Vector2d> samples{at + Eigen::Vector2d(trunk.radius, 0), at - Eigen::Vector2d(trunk.radius, 0),
                                         at + Eigen::Vector2d(0, trunk.radius), at - Eigen::Vector2d(0, trunk.radius)};
    if (!footprint_clear(world, samples, side > 0 ? 1 : -1, min_d)) return;
    world.cylinders.push_back(trunk);
    world.cylinders.push_back(crown);
  };

  for (int side : {-1, 1}) {
    // Buildings and, in the gaps, trees.
    double s = s_lo + rng.uniform(0, 10);
    while (s < s_hi - 8) {
      if (!rng.chance(density)) {
        const double gap = rng.uniform(6, 25);
        for (double t = s + rng.uniform(1, 5); t < s + gap - 1; t += rng.uniform(5, 10)) {
          if (rng.chance(0.6)) add_tree(place(t, side * (outer + rng.uniform(1.5, 6.0))), side, outer - 0.5);
        }
        s += gap;
        continue;
      }
      SynthBox b;
      const double w = rng.uniform(8, 26), depth = rng.uniform(8, 20);
      b.height = rng.uniform(5, 14) + (rng.chance(tall) ? rng.uniform(6, 22) : 0.0);
      const double setback = rng.uniform(0.3, 4.0);
      const double sc = s + 0.5 * w;
      b.center = place(sc, side * (outer + setback + 0.5 * depth));
      b.yaw = path.heading(sc);
      b.half_length = 0.5 * w;
      b.half_width = 0.5 * depth;
      const auto& palette = kBuildingColours[static_cast<size_t>(rng.integer(0, kBuildingColours.size() - 1))];
      b.albedo = jitter_colour(rng, palette, 0.08);
      b.material = SynthMaterial::kBuilding;
      b.variant = rng.bits();
      if (footprint_clear(world, footprint_samples(b), side, outer - 0.5)) world.boxes.push_back(b);
      s += w + rng.uniform(0, 3);
    }

    // Lamp posts at the kerb, with an arm over the road.
    const double pole_d = side * (kerb_out + 0.4);
    for (double t = s_lo + rng.uniform(0, 30); t < s_hi; t += rng.uniform(22, 40)) {
      SynthCylinder pole;
      pole.center = place(t, pole_d);
      pole.radius = rng.uniform(0.11, 0.16);
      pole.height = rng.uniform(6.5, 9.0);
      pole.albedo = jitter_colour(rng, V3{0.48, 0.49, 0.50}, 0.1);
      pole.material = SynthMaterial::kMetal;
      pole.variant = rng.bits();
      world.cylinders.push_back(pole);
      SynthBox arm;
      arm.center = place(t, pole_d - side * 0.9);
      arm.yaw = path.heading(t);
      arm.half_length = 0.12;
      arm.half_width = 0.95;
      arm.base = pole.height - 0.3;
      arm.height = 0.22;
      arm.albedo = pole.albedo;
      arm.material = SynthMaterial::kPlain;
      arm.variant = rng.bits();
      world.boxes.push_back(arm);
      if (street_trees && rng.chance(0.5)) add_tree(place(t + rng.uniform(8, 14), side * (kerb_out + 1.0)), side, kerb_out);
    }

    // Street furniture on the pavement: bins, cabinets, bollards.
    for (double t = s_lo + rng.uniform(0, 20); t < s_hi; t += rng.uniform(10, 30)) {
      const double d = side * (kerb_out + rng.uniform(0.6, std::max(0.7, road.pavement_width - 0.5)));
      if (rng.chance(0.3)) {
        SynthCylinder bollard;
        bollard.center = place(t, d);
        bollard.radius = rng.uniform(0.08, 0.14);
        bollard.height = rng.uniform(0.8, 1.1);
        bollard.albedo = jitter_colour(rng, V3{0.2, 0.2, 0.22}, 0.2);
        bollard.material = SynthMaterial::kMetal;
        bollard.variant = rng.bits();
        world.cylinders.push_back(bollard);
        continue;
      }
      SynthBox b;
      b.center = place(t, d);
      b.yaw = path.heading(t) + rng.uniform(-0.1, 0.1);
      b.half_length = rng.uniform(0.25, 0.7);
      b.half_width = rng.uniform(0.25, 0.45);
      b.height = rng.uniform(0.8, 1.6);
      static const std::array<V3, 4> furniture = {V3{0.15, 0.35, 0.20}, V3{0.55, 0.55, 0.52}, V3{0.2, 0.25, 0.45},
                                                  V3{0.6, 0.45, 0.15}};
      b.albedo = jitter_colour(rng, furniture[static_cast<size_t>(rng.integer(0, 3))], 0.1);
      b.variant = rng.bits();
      if (footprint_clear(world, footprint_samples(b), side, kerb_out)) world.boxes.push_back(b);
    }
  }

  // Cars: parked in the parking strips and (static) in the oncoming lanes.
  auto add_car = [&](double s, double d, bool flip, int side, double min_d) {
    const bool van = rng.chance(0.12);
    const double length = van ? rng.uniform(5.0, 7.0) : rng.uniform(3.9, 4.9);
    const double width = van ? rng.uniform(1.9, 2.2) : rng.uniform(1.7, 1.95);
    const double yaw = path.heading(s) + (flip ? kPi : 0.0) + rng.uniform(-0.05, 0.05);
    const Eigen::Vector3d paint = jitter_colour(rng, kCarColours[static_cast<size_t>(rng.integer(0, kCarColours.size() - 1))], 0.06);
    SynthBox body;
    body.center = place(s, d);
    body.yaw = yaw;
    body.half_length = 0.5 * length;
    body.half_width = 0.5 * width;
    body.base = 0.22;
    body.height = van ? rng.uniform(1.9, 2.5) : rng.uniform(0.65, 0.85);
    body.albedo = paint;
    body.material = SynthMaterial::kCarBody;
    body.variant = rng.bits();
    if (!footprint_clear(world, footprint_samples(body), side, min_d)) return;
    world.boxes.push_back(body);
    SynthBox cabin = body;
    const double back = van ? 0.0 : rng.uniform(0.05, 0.2) * length;
    const double cabin_len = van ? 0.18 * length : rng.uniform(0.45, 0.55) * length;
    // Van: the cabin is the windscreen band at the front; car: a glasshouse set back a little.
    const double offset = van ? 0.5 * length - 0.5 * cabin_len : -back + 0.05 * length;
    const double cy = std::cos(yaw), sy = std::sin(yaw);
    cabin.center = body.center + offset * Eigen::Vector2d(cy, sy);
    cabin.half_length = 0.5 * cabin_len;
    cabin.half_width = 0.5 * width - (van ? 0.02 : 0.1);
    cabin.base = body.base + body.height - (van ? 0.8 : 0.0);
    cabin.height = van ? 0.8 : rng.uniform(0.5, 0.65);
    cabin.material = SynthMaterial::kCarCabin;
    cabin.variant = rng.bits();
    world.boxes.push_back(cabin);
  };
  for (int side : {-1, 1}) {
    if (road.parking_width > 0) {
      const double occupancy = rng.uniform(0.3, 0.8);
      for (double s = s_lo + rng.uniform(0, 6); s < s_hi;) {
        const double length_slot = rng.uniform(5.5, 7.5);
        if (rng.chance(occupancy)) {
          add_car(s + 0.5 * length_slot, side * (half + 0.5 * road.parking_width + rng.uniform(-0.1, 0.1)), side > 0,
                  side, half + 0.05);
        }
        s += length_slot;
      }
    }
  }
  for (int64_t lane = 0; lane < road.lanes_per_side; ++lane) {
    for (double s = s_lo + rng.uniform(0, 30); s < s_hi; s += rng.uniform(12, 60)) {
      if (rng.chance(0.5)) add_car(s, (static_cast<double>(lane) + 0.5) * road.lane_width, true, 1, 0.15);
    }
  }
  world.build();

  // Frames.
  const int64_t t0_us = 1600000000000000LL + scene_index * 10000000000LL + rng.integer(0, 999999);
  for (int64_t k = 0; k < options.frames; ++k) {
    const double t = dt * static_cast<double>(k);
    const double s = speed.distance(t);
    const Eigen::Vector2d p = path.position(s);
    const double psi = path.heading(s);
    FrameInfo frame;
    frame.timestamp_us = t0_us + static_cast<int64_t>(std::llround(t * 1e6));
    frame.world_from_ego = Eigen::Matrix4d::Identity();
    frame.world_from_ego(0, 0) = std::cos(psi), frame.world_from_ego(0, 1) = -std::sin(psi);
    frame.world_from_ego(1, 0) = std::sin(psi), frame.world_from_ego(1, 1) = std::cos(psi);
    frame.world_from_ego(0, 3) = p.x(), frame.world_from_ego(1, 3) = p.y();
    scene.info.frames.push_back(std::move(frame));
    scene.speeds.push_back(speed.speed(t));
  }
  return scene;
}

std::vector<RenderedView> render_frame(const SynthScene& scene, int64_t frame, const RenderOptions& options) {
  TRIG_CHECK(frame >= 0 && frame < static_cast<int64_t>(scene.info.frames.size()), "", "frame", "frame ", frame,
             " out of range (", scene.info.frames.size(), " frames)");
  const Eigen::Matrix4d& world_from_ego = scene.info.frames[static_cast<size_t>(frame)].world_from_ego;
  std::vector<RenderedView> views;
  for (const auto& cam : scene.info.cameras) views.push_back(render_view(scene.world, cam, world_from_ego * cam.ego_from_cam, options));
  return views;
}

std::vector<std::filesystem::path> write_synthetic_scenes(const std::filesystem::path& dir, const SynthOptions& options,
                                                          int threads) {
  options.check();
  RenderOptions render;
  render.max_depth = options.max_depth;
  render.shadows = options.shadows;
  render.threads = threads;
  PreparedWriterOptions writer_options;
  writer_options.image_format = options.image_format;
  std::vector<std::filesystem::path> out;
  for (int64_t i = 0; i < options.scenes; ++i) {
    const int64_t index = options.first_scene + i;
    const auto start = std::chrono::steady_clock::now();
    const SynthScene scene = generate_scene(options, index);
    PreparedSceneWriter writer(dir / scene.info.scene, scene.info, writer_options);
    for (int64_t k = 0; k < options.frames; ++k) {
      const auto views = render_frame(scene, k, render);
      std::vector<at::Tensor> images, depth;
      for (const auto& v : views) {
        images.push_back(v.image);
        depth.push_back(v.depth);
      }
      const auto& frame = scene.info.frames[static_cast<size_t>(k)];
      writer.add_frame(frame.timestamp_us, frame.world_from_ego, images, depth);
    }
    writer.finish();
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    double mean_speed = 0;
    for (double v : scene.speeds) mean_speed += v / static_cast<double>(scene.speeds.size());
    spdlog::info("trig_synth: scene {}/{} {}: {} frames x {} cameras at {}x{}, {} boxes, {} cylinders, {:.1f} m/s, {:.1f} s",
                 i + 1, options.scenes, scene.info.scene, options.frames, options.cameras, options.width, options.height,
                 scene.world.boxes.size(), scene.world.cylinders.size(), mean_speed, seconds);
    out.push_back(writer.dir());
  }
  return out;
}

// ---- contact sheet --------------------------------------------------------------------------------

namespace {
// Google's polynomial fit of the Turbo colour map, x in [0,1].
V3 turbo(double x) {
  x = std::clamp(x, 0.0, 1.0);
  const double r = 0.13572138 + x * (4.61539260 + x * (-42.66032258 + x * (132.13108234 + x * (-152.94239396 + x * 59.28637943))));
  const double g = 0.09140261 + x * (2.19418839 + x * (4.84296658 + x * (-14.18503333 + x * (4.27729857 + x * 2.82956604))));
  const double b = 0.10667330 + x * (12.64194608 + x * (-60.58204836 + x * (110.36276771 + x * (-89.90310912 + x * 27.34824973))));
  return {r, g, b};
}
}  // namespace

at::Tensor contact_sheet(const std::vector<RenderedView>& views, double max_depth, int64_t max_width) {
  TRIG_CHECK(!views.empty(), "", "contact sheet", "no views");
  TRIG_CHECK(max_width >= 1, "", "max_width", "must be >= 1");
  const int64_t h = views[0].image.size(1), w = views[0].image.size(2);
  const int64_t n = static_cast<int64_t>(views.size());
  for (const auto& v : views) {
    TRIG_CHECK(v.image.dim() == 3 && v.image.size(0) == 3 && v.image.size(1) == h && v.image.size(2) == w &&
                   v.image.scalar_type() == at::kByte && v.depth.sizes() == at::IntArrayRef({h, w}),
               "", "contact sheet", "all views need [3,H,W] uint8 images and [H,W] depth of one size");
  }
  const int64_t full_w = n * w, full_h = 2 * h;
  const int64_t f = std::max<int64_t>(1, (full_w + max_width - 1) / max_width);
  const int64_t out_w = full_w / f, out_h = full_h / f;
  std::vector<double> acc(static_cast<size_t>(3 * out_w * out_h), 0.0);
  const double near = 2.0;
  for (int64_t c = 0; c < n; ++c) {
    const auto img = views[static_cast<size_t>(c)].image.contiguous();
    const auto dep = views[static_cast<size_t>(c)].depth.to(at::kFloat).contiguous();
    const uint8_t* ip = img.data_ptr<uint8_t>();
    const float* dp = dep.data_ptr<float>();
    for (int64_t y = 0; y < full_h; ++y) {
      const int64_t oy = y / f;
      if (oy >= out_h) break;
      for (int64_t x = 0; x < w; ++x) {
        const int64_t ox = (c * w + x) / f;
        if (ox >= out_w) continue;
        V3 col;
        if (y < h) {
          const size_t at = static_cast<size_t>(y * w + x);
          col = {ip[at] / 255.0, ip[h * w + at] / 255.0, ip[2 * h * w + at] / 255.0};
        } else {
          const double d = dp[(y - h) * w + x];
          col = d > 0 ? turbo((1.0 / d - 1.0 / max_depth) / (1.0 / near - 1.0 / max_depth)) : V3{0, 0, 0};
        }
        const size_t o = static_cast<size_t>(oy * out_w + ox);
        acc[o] += col.x;
        acc[static_cast<size_t>(out_w * out_h) + o] += col.y;
        acc[static_cast<size_t>(2 * out_w * out_h) + o] += col.z;
      }
    }
  }
  at::Tensor sheet = at::empty({3, out_h, out_w}, at::kByte);
  uint8_t* sp = sheet.data_ptr<uint8_t>();
  const double inv = 1.0 / static_cast<double>(f * f);
  for (size_t i = 0; i < acc.size(); ++i) sp[i] = to_byte(acc[i] * inv);
  return sheet;
}

}  // namespace trig::data
