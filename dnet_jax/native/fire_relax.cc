// One FIRE relaxation of a masked spring network as one compiled loop: an XLA FFI custom call
// (CPU), built and loaded by dnet_jax/native/__init__.py.
//
// It runs jax-md's `minimize.fire_descent` step for step (velocity Verlet, the FIRE velocity
// mixing, the adaptive time step and mixing parameter, both held in float16 as jax-md holds
// them) on the analytic spring forces of `dnet_jax.energy.spring_forces`, with the stopping rule
// of `dnet_jax.minimise.fire.relax` (rms force over valid nodes below `tol`, at most
// `max_steps` steps). The difference from the XLA loop is only where the work happens: each
// FIRE step is one sweep over the bonds (gather both ends, the pull, both scatter-adds) and one
// sweep over the nodes (Verlet, the three norms, the mixing, the next position update) instead
// of a dozen separate sweeps. Summation orders differ, so results agree to round-off.
//
// Units and shapes: positions are fractional, (n, 2); the box (2, 2) maps them to real space
// (r = box @ s); bonds (b, 2) int32 node pairs with fixed integer images (b, 2) (whole cells,
// fractional); k = mu / l0 (b,), zero for a broken or padding bond; l0 (b,); valid (n,) marks
// real nodes (padding nodes get zero force and never move).
//
// `threads` > 1 splits the bond sweep over that many threads, each adding into its own force
// buffer (summed in a fixed order afterwards, so results do not depend on scheduling).

#include <cmath>
#include <cstdint>
#include <exception>
#include <string>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// x rounded to the nearest float16 value (ties to even), subnormals included: what XLA's
// float16 arithmetic gives for the product of two float16 numbers (exact in double). Written
// out rather than with _Float16, which older compilers lack. The values here (time steps,
// mixing parameters) lie far inside float16's range.
inline double half(double x) {
  if (x == 0.0 || !std::isfinite(x)) return x;
  int e = 0;
  std::frexp(x, &e);                              // |x| = m 2^e, m in [0.5, 1)
  const int q = e - 11 > -24 ? e - 11 : -24;      // 11 significant bits; subnormal quantum 2^-24
  return std::ldexp(std::nearbyint(std::ldexp(x, -q)), q);
}

struct Net {
  int64_t n, b;
  const int32_t* bonds;
  const double* images;
  const double* k;
  const double* l0;
  const bool* valid;
  double box[4];
};

// Forces (scaled by c) from bonds [lo, hi) (of `list`, if given) added into f (zeroed by the
// caller).
void bond_sweep(const Net& net, const double* s, double c, int64_t lo, int64_t hi, double* f,
                const int32_t* list = nullptr) {
  const double b00 = net.box[0], b01 = net.box[1], b10 = net.box[2], b11 = net.box[3];
  for (int64_t at = lo; at < hi; ++at) {
    const int64_t e = list ? list[at] : at;
    const int32_t i = net.bonds[2 * e], j = net.bonds[2 * e + 1];
    const double u = s[2 * j] - s[2 * i] + net.images[2 * e];
    const double v = s[2 * j + 1] - s[2 * i + 1] + net.images[2 * e + 1];
    const double dx = b00 * u + b01 * v;
    const double dy = b10 * u + b11 * v;
    const double l = std::sqrt(dx * dx + dy * dy);
    const double w = c * (net.k[e] * (l - net.l0[e]) / (l > 0 ? l : 1.0));
    const double px = w * dx, py = w * dy;
    f[2 * i] += px;
    f[2 * i + 1] += py;
    f[2 * j] -= px;
    f[2 * j + 1] -= py;
  }
}

// The force pass. Where some nodes are held (not `valid`: padding, or the nodes outside a
// patch relaxation), it sweeps only the bonds that touch a moving node and zeroes only what
// they touch: the forces on moving nodes are bit for bit those of the full sweep (the same
// bonds add in the same order), at a cost proportional to the patch.
class Forces {
 public:
  Forces(const Net& net, int threads) : net_(net), threads_(threads < 1 ? 1 : threads) {
    bool all = true;
    for (int64_t i = 0; i < net.n; ++i) all = all && net.valid[i];
    if (!all) {
      std::vector<char> touched(static_cast<size_t>(net.n), 0);
      for (int64_t e = 0; e < net.b; ++e) {
        const int32_t i = net.bonds[2 * e], j = net.bonds[2 * e + 1];
        if (net.valid[i] || net.valid[j]) {
          list_.push_back(static_cast<int32_t>(e));
          touched[static_cast<size_t>(i)] = touched[static_cast<size_t>(j)] = 1;
        }
      }
      for (int64_t i = 0; i < net.n; ++i)
        if (touched[static_cast<size_t>(i)]) nodes_.push_back(static_cast<int32_t>(i));
    }
    listed_ = !all;
    count_ = listed_ ? static_cast<int64_t>(list_.size()) : net.b;
    if (threads_ > 1) extra_.assign(static_cast<size_t>(threads_ - 1), std::vector<double>());
    for (auto& buf : extra_) buf.assign(static_cast<size_t>(2 * net.n), 0.0);
  }

  // f <- c * forces(s) at every moving node; zero at held nodes the sweep touches (the
  // caller zeroes the rest once).
  void operator()(const double* s, double c, double* f) {
    const int32_t* list = listed_ ? list_.data() : nullptr;
    clear(f);
    if (threads_ == 1) {
      bond_sweep(net_, s, c, 0, count_, f, list);
    } else {
      std::vector<std::thread> pool;
      const int64_t chunk = (count_ + threads_ - 1) / threads_;
      for (int t = 1; t < threads_; ++t) {
        double* buf = extra_[static_cast<size_t>(t - 1)].data();
        const int64_t lo = t * chunk, hi = std::min(count_, (t + 1) * chunk);
        pool.emplace_back([this, s, c, lo, hi, buf, list] {
          clear(buf);
          if (lo < hi) bond_sweep(net_, s, c, lo, hi, buf, list);
        });
      }
      bond_sweep(net_, s, c, 0, std::min(count_, chunk), f, list);
      for (auto& th : pool) th.join();
      for (auto& buf : extra_) {
        if (listed_) {
          for (int32_t i : nodes_) {
            f[2 * i] += buf[2 * static_cast<size_t>(i)];
            f[2 * i + 1] += buf[2 * static_cast<size_t>(i) + 1];
          }
        } else {
          for (int64_t a = 0; a < 2 * net_.n; ++a) f[a] += buf[static_cast<size_t>(a)];
        }
      }
    }
    if (listed_) {
      for (int32_t i : nodes_)
        if (!net_.valid[i]) f[2 * i] = f[2 * i + 1] = 0.0;
    }
  }

 private:
  void clear(double* f) const {
    if (listed_) {
      for (int32_t i : nodes_) f[2 * i] = f[2 * i + 1] = 0.0;
    } else {
      for (int64_t a = 0; a < 2 * net_.n; ++a) f[a] = 0.0;
    }
  }

  const Net& net_;
  int threads_;
  bool listed_ = false;
  int64_t count_ = 0;
  std::vector<int32_t> list_, nodes_;
  std::vector<std::vector<double>> extra_;
};

// What the kernels need of their inputs: the array sizes of a network of n nodes and b bonds,
// and every bond's ends among the nodes (else memory out of bounds). Empty if all is well.
std::string check(const Net& net, size_t box, size_t images, size_t k, size_t l0,
                  size_t valid) {
  const size_t n = static_cast<size_t>(net.n), b = static_cast<size_t>(net.b);
  if (box != 4) return "box must be (2, 2)";
  if (images != 2 * b || k != b || l0 != b) return "images (b, 2), k (b,), l0 (b,) expected";
  if (valid != n) return "valid (n,) expected";
  for (size_t a = 0; a < 2 * b; ++a)
    if (net.bonds[a] < 0 || static_cast<size_t>(net.bonds[a]) >= n)
      return "a bond's node index lies outside [0, n)";
  return "";
}

ffi::Error FireRelaxImpl(ffi::Buffer<ffi::F64> s0, ffi::Buffer<ffi::F64> box,
                         ffi::Buffer<ffi::F64> inv_box, ffi::Buffer<ffi::S32> bonds,
                         ffi::Buffer<ffi::F64> images, ffi::Buffer<ffi::F64> k,
                         ffi::Buffer<ffi::F64> l0, ffi::Buffer<ffi::PRED> valid,
                         ffi::Buffer<ffi::F64> mass, ffi::ResultBuffer<ffi::F64> s_out,
                         ffi::ResultBuffer<ffi::F64> f_out, ffi::ResultBuffer<ffi::S32> steps_out,
                         double force_scale, double dt_start, double dt_max, int64_t n_min,
                         double f_inc, double f_dec, double alpha_start, double f_alpha,
                         double tol, int64_t max_steps, int64_t threads) {
  const auto sd = s0.dimensions();
  const auto bd = bonds.dimensions();
  if (sd.size() != 2 || sd[1] != 2 || bd.size() != 2 || bd[1] != 2)
    return ffi::Error::InvalidArgument("fire_relax: positions and bonds must be (n, 2), (b, 2)");
  Net net{sd[0], bd[0], bonds.typed_data(), images.typed_data(), k.typed_data(),
          l0.typed_data(), valid.typed_data(), {}};
  const std::string bad = check(net, box.element_count(), images.element_count(),
                                k.element_count(), l0.element_count(), valid.element_count());
  if (!bad.empty()) return ffi::Error::InvalidArgument("fire_relax: " + bad);
  if (inv_box.element_count() != 4 || mass.element_count() != 1)
    return ffi::Error::InvalidArgument("fire_relax: inverse box (2, 2) and mass () expected");
  if (threads < 1 || threads > 64)
    return ffi::Error::InvalidArgument("fire_relax: threads must lie in [1, 64]");
  try {
  for (int a = 0; a < 4; ++a) net.box[a] = box.typed_data()[a];
  const double* ib = inv_box.typed_data();
  const double m = mass.typed_data()[0];
  const double c = force_scale;
  const int64_t n = net.n, n2 = 2 * n;

  double* s = s_out->typed_data();
  double* f = f_out->typed_data();
  for (int64_t a = 0; a < n2; ++a) s[a] = s0.typed_data()[a];
  for (int64_t a = 0; a < n2; ++a) f[a] = 0.0;
  std::vector<double> p(static_cast<size_t>(n2), 0.0);
  std::vector<int32_t> moving;  // the nodes that move (all valid ones), ascending
  for (int64_t i = 0; i < n; ++i)
    if (net.valid[i]) moving.push_back(static_cast<int32_t>(i));
  const bool all = static_cast<int64_t>(moving.size()) == n;
  // Loops over the moving nodes only: held nodes have zero force and velocity, so skipping
  // them changes no sum (a patch relaxation costs in proportion to its patch).
  auto each = [&](auto&& body) {
    if (all) {
      for (int64_t i = 0; i < n; ++i) body(i);
    } else {
      for (int32_t i : moving) body(static_cast<int64_t>(i));
    }
  };
  const double count = static_cast<double>(moving.empty() ? 1 : moving.size());

  Forces forces(net, static_cast<int>(threads));
  forces(s, c, f);
  double dt = dt_start, alpha = alpha_start;  // float16 values, as jax-md holds them
  int64_t n_pos = 0, step = 0;
  // The stopping rule on the physical force F / c: rms over valid nodes below tol.
  double f2 = 0.0;
  each([&](int64_t i) { f2 += f[2 * i] * f[2 * i] + f[2 * i + 1] * f[2 * i + 1]; });
  // Each pass: [half kick, drift] (fused with the last step's mixing), forces, [half kick,
  // norms, stopping sum]; jax-md's order of operations, step for step.
  bool first = true;
  double mix_alpha = 0.0, p_norm = 0.0, f_norm = 1.0;
  bool keep = true;
  while (step < max_steps && std::sqrt(f2 / (c * c) / count) >= tol) {
    const float dt32 = static_cast<float>(dt);  // jax-md: dt as float32, dt / 2 in float32
    const double dt_2 = static_cast<double>(static_cast<float>(dt32 / 2.0f));
    const double dtd = static_cast<double>(dt32);
    each([&](int64_t i) {
      double px = p[2 * i], py = p[2 * i + 1];
      if (!first) {  // the last step's velocity mixing and reset
        const double mx = px + mix_alpha * (f[2 * i] * p_norm / f_norm - px);
        const double my = py + mix_alpha * (f[2 * i + 1] * p_norm / f_norm - py);
        px = keep ? mx : 0.0 * mx;
        py = keep ? my : 0.0 * my;
      }
      px += dt_2 * f[2 * i];
      py += dt_2 * f[2 * i + 1];
      p[2 * i] = px;
      p[2 * i + 1] = py;
      const double rx = dtd * px / m, ry = dtd * py / m;  // real step -> fractional
      s[2 * i] += ib[0] * rx + ib[1] * ry;
      s[2 * i + 1] += ib[2] * rx + ib[3] * ry;
    });
    first = false;
    forces(s, c, f);
    double ff = 0.0, pp = 0.0, fp = 0.0;
    f2 = 0.0;
    each([&](int64_t i) {
      const double fx = f[2 * i], fy = f[2 * i + 1];
      const double px = p[2 * i] + dt_2 * fx, py = p[2 * i + 1] + dt_2 * fy;
      p[2 * i] = px;
      p[2 * i + 1] = py;
      ff += fx * fx + fy * fy;
      pp += px * px + py * py;
      fp += fx * px + fy * py;
      f2 += fx * fx + fy * fy;
    });
    f_norm = std::sqrt(0.0 + ff + 1e-6);
    p_norm = std::sqrt(pp);
    keep = fp >= 0;
    mix_alpha = alpha;
    n_pos = keep ? n_pos + 1 : 0;
    if (fp > 0 && n_pos > n_min) {
      const double grown = half(dt * f_inc);
      dt = grown < dt_max ? grown : dt_max;
      alpha = half(alpha * f_alpha);
    }
    if (fp < 0) {
      dt = half(dt * f_dec);
      alpha = alpha_start;
    }
    ++step;
  }
  for (int64_t a = 0; a < n2; ++a) f[a] /= c;
  steps_out->typed_data()[0] = static_cast<int32_t>(step);
  } catch (const std::exception& e) {  // no exception may cross into XLA
    return ffi::Error::Internal(std::string("fire_relax: ") + e.what());
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(DnetFireRelax, FireRelaxImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()   // s0 (n, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // box (2, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // inverse box (2, 2)
                                  .Arg<ffi::Buffer<ffi::S32>>()   // bonds (b, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // images (b, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // k (b,)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // l0 (b,)
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // valid (n,)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // mass ()
                                  .Ret<ffi::Buffer<ffi::F64>>()   // positions (n, 2)
                                  .Ret<ffi::Buffer<ffi::F64>>()   // force (n, 2)
                                  .Ret<ffi::Buffer<ffi::S32>>()   // steps ()
                                  .Attr<double>("force_scale")
                                  .Attr<double>("dt_start")
                                  .Attr<double>("dt_max")
                                  .Attr<int64_t>("n_min")
                                  .Attr<double>("f_inc")
                                  .Attr<double>("f_dec")
                                  .Attr<double>("alpha_start")
                                  .Attr<double>("f_alpha")
                                  .Attr<double>("tol")
                                  .Attr<int64_t>("max_steps")
                                  .Attr<int64_t>("threads"));

// The force pass alone (physical forces, no scaling): the compiled loop that the benchmarks
// (scripts/bench_forces.py) measure a FIRE step against, and the tests check against
// `dnet_jax.energy.spring_forces`.
namespace {

ffi::Error SpringForcesImpl(ffi::Buffer<ffi::F64> s, ffi::Buffer<ffi::F64> box,
                            ffi::Buffer<ffi::S32> bonds, ffi::Buffer<ffi::F64> images,
                            ffi::Buffer<ffi::F64> k, ffi::Buffer<ffi::F64> l0,
                            ffi::Buffer<ffi::PRED> valid, ffi::ResultBuffer<ffi::F64> f_out,
                            int64_t threads) {
  const auto sd = s.dimensions();
  const auto bd = bonds.dimensions();
  if (sd.size() != 2 || sd[1] != 2 || bd.size() != 2 || bd[1] != 2)
    return ffi::Error::InvalidArgument("spring_forces: positions and bonds must be (n, 2), (b, 2)");
  Net net{sd[0], bd[0], bonds.typed_data(), images.typed_data(), k.typed_data(),
          l0.typed_data(), valid.typed_data(), {}};
  const std::string bad = check(net, box.element_count(), images.element_count(),
                                k.element_count(), l0.element_count(), valid.element_count());
  if (!bad.empty()) return ffi::Error::InvalidArgument("spring_forces: " + bad);
  if (threads < 1 || threads > 64)
    return ffi::Error::InvalidArgument("spring_forces: threads must lie in [1, 64]");
  for (int a = 0; a < 4; ++a) net.box[a] = box.typed_data()[a];
  try {
    double* f = f_out->typed_data();
    for (int64_t a = 0; a < 2 * net.n; ++a) f[a] = 0.0;
    Forces forces(net, static_cast<int>(threads));
    forces(s.typed_data(), 1.0, f);
  } catch (const std::exception& e) {
    return ffi::Error::Internal(std::string("spring_forces: ") + e.what());
  }
  return ffi::Error::Success();
}

}  // namespace

XLA_FFI_DEFINE_HANDLER_SYMBOL(DnetSpringForces, SpringForcesImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::F64>>()   // positions (n, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // box (2, 2)
                                  .Arg<ffi::Buffer<ffi::S32>>()   // bonds (b, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // images (b, 2)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // k (b,)
                                  .Arg<ffi::Buffer<ffi::F64>>()   // l0 (b,)
                                  .Arg<ffi::Buffer<ffi::PRED>>()  // valid (n,)
                                  .Ret<ffi::Buffer<ffi::F64>>()   // force (n, 2)
                                  .Attr<int64_t>("threads"));
