// fec/kernels/gemm.hpp: C = alpha * op(A) op(B) + beta * C on row-major buffers. The only
// place fec multiplies matrices; every matmul, linear and convolution lowers to it.
//
// Kernels: float matrix-matrix products on x86-64 run fec's AVX-512 or AVX2+FMA kernel
// (gemm_simd.hpp), picked by a CPU check whatever the compiler flags; everything else
// (double, matrix-vector shapes, other CPUs, set_gemm_isa(GemmIsa::portable)) runs Eigen's
// kernels (or the BLAS behind Eigen with EIGEN_USE_BLAS, which also turns the SIMD path off).
//
// Threads: fec, not Eigen, parallelises GEMM. The SIMD path cuts C into tasks by shape alone
// (gemm_simd.hpp). On the Eigen path, large products are cut into fixed blocks of
// kGemmRowBlock rows of C — the cut depends on the shapes only, never on the thread count —
// and each block is one single-threaded Eigen product, run on parallel_for's threads. Every
// element of C is therefore summed in the same order with 1 thread or 16: results are
// bitwise independent of the thread count. (Eigen's own threaded GEMM picks its depth
// blocking from the thread count, so its last bits change with it.)
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <new>
#include <type_traits>
#include <vector>

#include "fec/core/allocator.hpp"
#include "fec/core/error.hpp"
#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"
#include "fec/kernels/gemm_simd.hpp"

namespace fec::kernels {

/// Rows of C per parallel GEMM block.
inline constexpr index_t kGemmRowBlock = 64;

namespace detail {

/// Eigen stays single-threaded: fec's parallel_for owns the threads (set once).
inline void keep_eigen_single_threaded() {
  static const bool once = [] {
    Eigen::setNbThreads(1);
    return true;
  }();
  (void)once;
}

/// Eigen's blocking sizes for one product, with the packing buffers supplied by fec.
template <class T>
class Level3Blocking : public Eigen::internal::level3_blocking<T, T> {
 public:
  Level3Blocking(index_t rows, index_t cols, index_t depth) {
    this->m_mc = rows;
    this->m_nc = cols;
    this->m_kc = depth;
    Eigen::internal::computeProductBlockingSizes<T, T, 1>(this->m_kc, this->m_mc, this->m_nc, Eigen::Index{1});
  }
  std::size_t size_a() const { return static_cast<std::size_t>(this->m_mc * this->m_kc); }
  std::size_t size_b() const { return static_cast<std::size_t>(this->m_kc * this->m_nc); }
  void set_buffers(T* a, T* b) {
    this->m_blockA = a;
    this->m_blockB = b;
  }
};

/// C (row-major, M x N) += alpha op(A) op(B), through Eigen's packed GEBP kernel. Row-major C
/// is column-major C^T = op(B)^T op(A)^T: B is the left operand, A the right one.
template <class T, bool TransA, bool TransB>
void gebp_product(index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda, const T* b, index_t ldb, T* c,
                  index_t ldc) {
  using Eigen::internal::general_matrix_matrix_product;
  constexpr int lhs_order = TransB ? Eigen::RowMajor : Eigen::ColMajor;
  constexpr int rhs_order = TransA ? Eigen::RowMajor : Eigen::ColMajor;
  Level3Blocking<T> blocking(n, m, k);
  // Per-thread packing buffers, grown once and reused (Eigen alone packs on the heap for
  // products over 128 KiB, on every call).
  T* buffer = fec::detail::thread_scratch<T>(fec::detail::ScratchSlot::gemm_packing,
                                             blocking.size_a() + blocking.size_b() + 16);
  const std::size_t a_elems = (blocking.size_a() + 15) / 16 * 16;  // keep blockB 64-byte aligned
  blocking.set_buffers(buffer, buffer + a_elems);
  general_matrix_matrix_product<Eigen::Index, T, lhs_order, false, T, rhs_order, false, Eigen::ColMajor, 1>::run(
      n, m, k, b, ldb, a, lda, c, 1, ldc, alpha, blocking, nullptr);
}

template <class T>
void gemm_block(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda,
                const T* b, index_t ldb, T beta, T* c, index_t ldc) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using CMap = Eigen::Map<const Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  using MMap = Eigen::Map<Mat, Eigen::Unaligned, Eigen::OuterStride<>>;
  MMap cm(c, m, n, Eigen::OuterStride<>(ldc));
  if (beta == T(0))
    cm.setZero();
  else if (beta != T(1))
    cm *= beta;
  if (k == 0) return;
  CMap am(a, trans_a ? k : m, trans_a ? m : k, Eigen::OuterStride<>(lda));
  CMap bm(b, trans_b ? n : k, trans_b ? k : n, Eigen::OuterStride<>(ldb));
  auto product = [&](const auto& lhs, const auto& rhs) {
    if (k + m + n < 20)  // tiny: coefficient-wise, as Eigen itself does below this size
      cm.noalias() += alpha * lhs.lazyProduct(rhs);
    else if (alpha == T(1))  // a row or a column of C: Eigen's matrix-vector kernels
      cm.noalias() += lhs * rhs;  // (a scaled operand would be evaluated into a heap temporary)
    else
      cm.noalias() += alpha * (lhs * rhs);
  };
  if (m > 1 && n > 1 && k + m + n >= 20) {  // matrix-matrix: packed kernel with fec's workspace
    if (!trans_a && !trans_b) gebp_product<T, false, false>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
    else if (trans_a && !trans_b) gebp_product<T, true, false>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
    else if (!trans_a && trans_b) gebp_product<T, false, true>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
    else gebp_product<T, true, true>(m, n, k, alpha, a, lda, b, ldb, c, ldc);
    return;
  }
  if (!trans_a && !trans_b) product(am, bm);
  else if (trans_a && !trans_b) product(am.transpose(), bm);
  else if (!trans_a && trans_b) product(am, bm.transpose());
  else product(am.transpose(), bm.transpose());
}

/// The row-split product of gemm() (blocks of kGemmRowBlock rows of C, a block per task) for
/// matrix-matrix shapes, with op(B) packed once instead of once per block. Each full block
/// makes exactly the calls that gebp_product makes for it — the same blocking (it depends on
/// the block's shape only), the same packed panels (packing is a copy), the same kernel calls
/// in the same order — so C gets the same bits; only the repeated packing of op(B), the Eigen
/// left operand, is gone (a tenth of a TD3 update with 256-wide layers at batch 256). The
/// last, shorter block, whose blocking can differ, goes through gemm_block itself.
template <class T, bool TransA, bool TransB>
void split_gebp_product(index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda, const T* b, index_t ldb,
                        T beta, T* c, index_t ldc) {
  using namespace Eigen::internal;
  using Traits = gebp_traits<T, T>;
  constexpr int lhs_order = TransB ? Eigen::RowMajor : Eigen::ColMajor;
  constexpr int rhs_order = TransA ? Eigen::RowMajor : Eigen::ColMajor;
  using LhsMapper = const_blas_data_mapper<T, Eigen::Index, lhs_order>;
  using RhsMapper = const_blas_data_mapper<T, Eigen::Index, rhs_order>;
  using ResMapper = blas_data_mapper<T, Eigen::Index, Eigen::ColMajor, Eigen::Unaligned, 1>;
  // Eigen's view: rows = n (lhs = op(B)^T), cols = the block's rows of C (rhs = op(A)^T), depth k.
  Level3Blocking<T> blocking(n, kGemmRowBlock, k);
  const index_t kc = blocking.kc(), mc = std::min<index_t>(n, blocking.mc()),
                nc = std::min<index_t>(kGemmRowBlock, blocking.nc());
  const auto round16 = [](index_t x) { return (x + 15) / 16 * 16; };  // keep every panel 64-byte aligned
  const index_t i_panels = (n + mc - 1) / mc, k_panels = (k + kc - 1) / kc;
  const index_t lhs_panel = round16(kc * mc);
  T* packed_lhs = fec::detail::thread_scratch<T>(fec::detail::ScratchSlot::gemm_shared_lhs,
                                                 static_cast<std::size_t>(i_panels * k_panels * lhs_panel));
  gemm_pack_lhs<T, Eigen::Index, LhsMapper, Traits::mr, Traits::LhsProgress, typename Traits::LhsPacket4Packing,
                lhs_order>
      pack_lhs;
  const LhsMapper lhs(b, ldb);
  for (index_t i2 = 0, ip = 0; i2 < n; i2 += mc, ++ip)
    for (index_t k2 = 0, kp = 0; k2 < k; k2 += kc, ++kp)
      pack_lhs(packed_lhs + (ip * k_panels + kp) * lhs_panel, lhs.getSubMapper(i2, k2), std::min(k2 + kc, k) - k2,
               std::min(i2 + mc, n) - i2);

  const index_t full_blocks = m / kGemmRowBlock, blocks = (m + kGemmRowBlock - 1) / kGemmRowBlock;
  parallel_for(0, blocks, 1, [&](index_t lo, index_t hi) {
    for (index_t blk = lo; blk < hi; ++blk) {
      const index_t r0 = blk * kGemmRowBlock, rows = std::min(kGemmRowBlock, m - r0);
      const T* a_blk = TransA ? a + r0 : a + r0 * lda;
      T* c_blk = c + r0 * ldc;
      if (blk >= full_blocks) {  // exactly what the per-block loop does with it
        gemm_block(TransA, TransB, rows, n, k, alpha, a_blk, lda, b, ldb, beta, c_blk, ldc);
        continue;
      }
      {  // beta, as gemm_block applies it
        Eigen::Map<Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>, Eigen::Unaligned,
                   Eigen::OuterStride<>>
            cm(c_blk, rows, n, Eigen::OuterStride<>(ldc));
        if (beta == T(0))
          cm.setZero();
        else if (beta != T(1))
          cm *= beta;
      }
      // This block's op(A)^T panels (k2, j2), packed once each; gebp_product packs them once
      // too when it can (pack_rhs_once), or repacks the same values for every i2.
      const index_t j_panels = (rows + nc - 1) / nc, rhs_panel = round16(kc * nc);
      T* packed_rhs = fec::detail::thread_scratch<T>(fec::detail::ScratchSlot::gemm_packing,
                                                     static_cast<std::size_t>(k_panels * j_panels * rhs_panel));
      gemm_pack_rhs<T, Eigen::Index, RhsMapper, Traits::nr, rhs_order> pack_rhs;
      gebp_kernel<T, T, Eigen::Index, ResMapper, Traits::mr, Traits::nr, false, false> gebp;
      const RhsMapper rhs(a_blk, lda);
      const ResMapper res(c_blk, ldc, 1);
      for (index_t k2 = 0, kp = 0; k2 < k; k2 += kc, ++kp)
        for (index_t j2 = 0, jp = 0; j2 < rows; j2 += nc, ++jp)
          pack_rhs(packed_rhs + (kp * j_panels + jp) * rhs_panel, rhs.getSubMapper(k2, j2), std::min(k2 + kc, k) - k2,
                   std::min(j2 + nc, rows) - j2);
      // Eigen's sequential loop order: i2, then k2 (C accumulates the depth panels in order), then j2.
      for (index_t i2 = 0, ip = 0; i2 < n; i2 += mc, ++ip)
        for (index_t k2 = 0, kp = 0; k2 < k; k2 += kc, ++kp)
          for (index_t j2 = 0, jp = 0; j2 < rows; j2 += nc, ++jp)
            gebp(res.getSubMapper(i2, j2), packed_lhs + (ip * k_panels + kp) * lhs_panel,
                 packed_rhs + (kp * j_panels + jp) * rhs_panel, std::min(i2 + mc, n) - i2, std::min(k2 + kc, k) - k2,
                 std::min(j2 + nc, rows) - j2, alpha);
    }
  });
}

/// Whether gemm() gives a float product of this shape to the SIMD kernel (when the CPU has
/// one): matrix-matrix shapes; a row or a column of C stays on Eigen's matrix-vector kernels.
inline bool takes_simd_path(index_t m, index_t n, index_t k) {
#if defined(EIGEN_USE_BLAS)
  (void)m, (void)n, (void)k;
  return false;
#else
  return m > 1 && n > 1 && k > 0 && m + n + k >= 20;
#endif
}

}  // namespace detail

/// Row-major GEMM with leading dimensions; op(X) is X or X^T as trans_x says.
/// op(A) is M x K, op(B) is K x N, C is M x N with leading dimension ldc.
template <class T>
void gemm(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, T alpha, const T* a, index_t lda, const T* b,
          index_t ldb, T beta, T* c, index_t ldc) {
  if (m == 0 || n == 0) return;
  if constexpr (std::is_same_v<T, float>) {
    if (detail::takes_simd_path(m, n, k) &&
        detail::simd_sgemm(gemm_isa(), trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc))
      return;
  }
  detail::keep_eigen_single_threaded();
  // Split only products worth it; the decision and the cut depend on the shapes alone.
  const bool split = m >= 2 * kGemmRowBlock && double(m) * double(n) * double(k) >= double(1 << 20);
  if (!split) {
    detail::gemm_block(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    return;
  }
#if !defined(EIGEN_USE_BLAS)  // with a BLAS behind Eigen, gebp_product is not what runs
  if (n > 1) {  // matrix-matrix blocks (gemm_block's gebp condition holds: rows >= 128, k >= 1)
    if (!trans_a && !trans_b) detail::split_gebp_product<T, false, false>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else if (trans_a && !trans_b) detail::split_gebp_product<T, true, false>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else if (!trans_a && trans_b) detail::split_gebp_product<T, false, true>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    else detail::split_gebp_product<T, true, true>(m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    return;
  }
#endif
  const index_t blocks = (m + kGemmRowBlock - 1) / kGemmRowBlock;
  parallel_for(0, blocks, 1, [&](index_t lo, index_t hi) {
    for (index_t blk = lo; blk < hi; ++blk) {
      const index_t r0 = blk * kGemmRowBlock, rows = std::min(kGemmRowBlock, m - r0);
      // Rows r0.. of op(A): rows of A, or columns of the stored A when transposed.
      const T* a_blk = trans_a ? a + r0 : a + r0 * lda;
      detail::gemm_block(trans_a, trans_b, rows, n, k, alpha, a_blk, lda, b, ldb, beta, c + r0 * ldc, ldc);
    }
  });
}

namespace detail {
inline bool& gemm_lhs_alive() {
  thread_local bool alive = false;
  return alive;
}
}  // namespace detail

/// op(A) [m, k] packed for the SIMD float kernel, kept by a PackedLhsCache: what it was packed
/// from (the matrix's address, its storage version, the layout) and the packed floats.
struct PackedLhs {
  GemmIsa isa = GemmIsa::portable;
  bool trans_a = false;
  index_t m = 0, k = 0, lda = 0;
  const float* a = nullptr;
  std::uint64_t version = 0;
  std::vector<float> floats;
};

/// A float matrix that is the left operand of many products across calls (a convolution
/// module's weights in inference), packed once and kept for as long as its address, storage
/// version (Tensor::version(), unique across storages and bumped by every write) and layout,
/// and the kernel gemm_isa() picks, stay the same; any change repacks. Thread-safe: threads
/// that share a const module share one immutable packed copy. Copies share that copy too.
/// get() returns null where there is no SIMD kernel (the caller then packs per call).
class PackedLhsCache {
 public:
  PackedLhsCache() = default;
  PackedLhsCache(const PackedLhsCache& other) : packed_(other.current()) {}
  PackedLhsCache& operator=(const PackedLhsCache& other) {
    if (this != &other) {
      auto p = other.current();
      const std::lock_guard<std::mutex> lock(mu_);
      packed_ = std::move(p);
    }
    return *this;
  }
  // Moves (noexcept, so containers of modules move them) take the copy without locking: an
  // object being moved from is not in use on another thread.
  PackedLhsCache(PackedLhsCache&& other) noexcept : packed_(std::move(other.packed_)) {}
  PackedLhsCache& operator=(PackedLhsCache&& other) noexcept {
    if (this != &other) packed_ = std::move(other.packed_);
    return *this;
  }
  ~PackedLhsCache() = default;

  std::shared_ptr<const PackedLhs> get(bool trans_a, index_t m, index_t k, const float* a, index_t lda,
                                       std::uint64_t version) const {
#if defined(FEC_HAS_SIMD_GEMM)
    const GemmIsa isa = gemm_isa();
    if (isa == GemmIsa::portable || m < 2 || k < 1) return nullptr;
    const std::lock_guard<std::mutex> lock(mu_);
    if (packed_ && packed_->isa == isa && packed_->trans_a == trans_a && packed_->m == m && packed_->k == k &&
        packed_->lda == lda && packed_->a == a && packed_->version == version)
      return packed_;
    auto p = std::make_shared<PackedLhs>();
    *p = PackedLhs{isa, trans_a, m, k, lda, a, version, {}};
    if (isa == GemmIsa::avx512) {
      p->floats.resize(simd_gemm::packed_a_floats<GemmIsa::avx512>(m, k));
      simd_gemm::pack_a_whole<GemmIsa::avx512>(trans_a, m, k, a, lda, p->floats.data());
    } else {
      p->floats.resize(simd_gemm::packed_a_floats<GemmIsa::avx2>(m, k));
      simd_gemm::pack_a_whole<GemmIsa::avx2>(trans_a, m, k, a, lda, p->floats.data());
    }
    packed_ = std::move(p);
    return packed_;
#else
    (void)trans_a, (void)m, (void)k, (void)a, (void)lda, (void)version;
    return nullptr;
#endif
  }

  /// Bytes of the packed copy held (0 when none).
  std::size_t bytes() const {
    const auto p = current();
    return p ? p->floats.size() * sizeof(float) : 0;
  }
  /// Drops the packed copy (products already holding it keep theirs).
  void clear() {
    const std::lock_guard<std::mutex> lock(mu_);
    packed_.reset();
  }

 private:
  std::shared_ptr<const PackedLhs> current() const {
    const std::lock_guard<std::mutex> lock(mu_);
    return packed_;
  }
  mutable std::mutex mu_;
  mutable std::shared_ptr<const PackedLhs> packed_;
};

/// The left operand op(A) [m, k] of several products gemm(trans_a, trans_b, m, n, k, ...) that
/// differ in op(B) and C (a convolution's weights against each column block and sample). On
/// the SIMD float path op(A) is packed once, here, into this thread's scratch, and product()
/// skips packing it; the results are gemm()'s bits either way. Elsewhere product() is gemm().
/// A holds this thread's packing slot: at most one GemmLhs per thread is alive at a time.
/// product() may run on other threads while this one keeps the GemmLhs alive.
template <class T>
class GemmLhs {
 public:
  GemmLhs(bool trans_a, index_t m, index_t k, const T* a, index_t lda)
      : trans_a_(trans_a), m_(m), k_(k), a_(a), lda_(lda) {
#if defined(FEC_HAS_SIMD_GEMM)
    if constexpr (std::is_same_v<T, float>) {
      isa_ = gemm_isa();
      if (isa_ == GemmIsa::portable || m < 2 || k < 1) return;
      FEC_CHECK(!detail::gemm_lhs_alive(), Error, "GemmLhs: another GemmLhs is alive on this thread");
      detail::gemm_lhs_alive() = true;
      const std::size_t floats = isa_ == GemmIsa::avx512 ? simd_gemm::packed_a_floats<GemmIsa::avx512>(m, k)
                                                         : simd_gemm::packed_a_floats<GemmIsa::avx2>(m, k);
      float* dst = fec::detail::thread_scratch<float>(fec::detail::ScratchSlot::gemm_prepacked_lhs, floats);
      if (isa_ == GemmIsa::avx512)
        simd_gemm::pack_a_whole<GemmIsa::avx512>(trans_a, m, k, a, lda, dst);
      else
        simd_gemm::pack_a_whole<GemmIsa::avx2>(trans_a, m, k, a, lda, dst);
      packed_ = dst;
    }
#endif
  }
  /// op(A) packed by a PackedLhsCache (float only): products read `packed`, which must
  /// outlive this GemmLhs; this thread's packing slot stays free.
  explicit GemmLhs(const PackedLhs& packed)
    requires std::is_same_v<T, float>
      : trans_a_(packed.trans_a), m_(packed.m), k_(packed.k), a_(packed.a), lda_(packed.lda), isa_(packed.isa),
        packed_(packed.floats.data()), owns_slot_(false) {}
  ~GemmLhs() {
    if (packed_ && owns_slot_) detail::gemm_lhs_alive() = false;
  }
  GemmLhs(const GemmLhs&) = delete;
  GemmLhs& operator=(const GemmLhs&) = delete;

  /// C [m, n] = alpha op(A) op(B) + beta C, op(B) [k, n].
  void product(bool trans_b, index_t n, T alpha, const T* b, index_t ldb, T beta, T* c, index_t ldc) const {
#if defined(FEC_HAS_SIMD_GEMM)
    if constexpr (std::is_same_v<T, float>) {
      if (packed_ && n > 0 && gemm_isa() == isa_ && detail::takes_simd_path(m_, n, k_)) {
        if (isa_ == GemmIsa::avx512 && simd_gemm::runs_direct<GemmIsa::avx512>(m_, n)) {
          simd_gemm::gemm_direct<GemmIsa::avx512>(trans_a_, trans_b, m_, n, k_, alpha, a_, lda_, b, ldb, beta, c, ldc,
                                                  packed_);
          return;
        }
        if (isa_ == GemmIsa::avx2 && simd_gemm::runs_direct<GemmIsa::avx2>(m_, n)) {
          simd_gemm::gemm_direct<GemmIsa::avx2>(trans_a_, trans_b, m_, n, k_, alpha, a_, lda_, b, ldb, beta, c, ldc,
                                                packed_);
          return;
        }
      }
    }
#endif
    gemm(trans_a_, trans_b, m_, n, k_, alpha, a_, lda_, b, ldb, beta, c, ldc);
  }

 private:
  bool trans_a_;
  index_t m_, k_;
  const T* a_;
  index_t lda_;
  GemmIsa isa_ = GemmIsa::portable;
  const float* packed_ = nullptr;
  bool owns_slot_ = true;  ///< packed into this thread's slot (the constructor from a matrix)
};

}  // namespace fec::kernels
