// fec/kernels/gemm_simd.hpp: fec's own single-precision GEMM for x86-64, AVX-512 and AVX2+FMA
// micro-kernels chosen at run time, for gemm() (gemm.hpp) to call on float products.
//
// Why: Eigen's GEBP kernel reached 61-67% of this machine's FMA peak at 256-1024, OpenBLAS's
// 87-91%; these kernels reach 91-93% (benchmarks/README.md, the issue 15 section). And a consumer who builds without -march gets
// Eigen's SSE kernel; these kernels are compiled with __attribute__((target)) whatever the
// consumer's flags, and picked by a CPU check (gemm_isa()), with gemm.hpp's Eigen path as the
// portable fallback.
//
// Layout (BLIS's packing, with C row-major and the vectors along C's rows):
//   both operands are packed once per call, in kKc-deep chunks of the depth: op(B) into strips
//   of kNr columns, each k-major (kNr floats per k, zero-padded past n), shared by the threads
//   (when C is one row block and op(B) is B, B's full strips are read in place instead);
//   op(A) into panels of kMr rows, each k-major, by the thread whose tasks read them, a row
//   block and a depth chunk at a time just before use (a short last panel runs a kernel
//   compiled for its row count, so no padding rows are computed);
//   C is cut into tasks of kMc rows by a group of strips (the cut depends on the shape only);
//   a task runs the micro-kernel over its (strip, panel) pairs chunk by chunk, strip outer, so
//   a strip (kKc x kNr floats) stays in L1 while the block's panels stream from L2.
//   The micro-kernel keeps a kMr x kNr tile of C in registers (AVX-512: 12 x 32 in 24 zmm;
//   AVX2: 6 x 16 in 12 ymm), one FMA per (row, vector) per k, and merges it into C with
//   masked loads and stores at the edges.
// Every element of C is summed by one task, depth chunk after depth chunk in order, so the
// result is bitwise the same for any thread count; it differs in the last bits from the Eigen
// path and between the two ISAs (different summation order and FMA use).
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <utility>

#include "fec/core/allocator.hpp"
#include "fec/core/parallel.hpp"
#include "fec/core/shape.hpp"

#if (defined(__x86_64__) || defined(_M_X64)) && (defined(__GNUC__) || defined(__clang__)) && \
    !defined(FEC_NO_SIMD_GEMM)
#define FEC_HAS_SIMD_GEMM 1
#include <immintrin.h>
#endif

namespace fec::kernels {

/// Which single-precision GEMM kernel gemm() runs: fec's AVX-512 or AVX2+FMA micro-kernel, or
/// Eigen's (the portable path, whatever the compiler flags give it).
enum class GemmIsa : int { portable = 0, avx2 = 1, avx512 = 2 };

inline const char* to_string(GemmIsa isa) {
  switch (isa) {
    case GemmIsa::avx512: return "avx512";
    case GemmIsa::avx2: return "avx2";
    default: return "portable";
  }
}

namespace detail {

/// The best kernel this CPU (and its OS, which must save the vector registers) can run.
inline GemmIsa detected_gemm_isa() {
#if defined(FEC_HAS_SIMD_GEMM)
  static const GemmIsa isa = [] {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return GemmIsa::avx512;
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return GemmIsa::avx2;
    return GemmIsa::portable;
  }();
  return isa;
#else
  return GemmIsa::portable;
#endif
}

/// The ceiling set_gemm_isa() put on the kernel (default: none).
inline std::atomic<int>& gemm_isa_ceiling() {
  static std::atomic<int> ceiling{static_cast<int>(GemmIsa::avx512)};
  return ceiling;
}

}  // namespace detail

/// The kernel float GEMMs run now: the CPU's best, capped by set_gemm_isa().
inline GemmIsa gemm_isa() {
  return static_cast<GemmIsa>(
      std::min(static_cast<int>(detail::detected_gemm_isa()), detail::gemm_isa_ceiling().load(std::memory_order_relaxed)));
}

/// Caps the float GEMM kernel at `isa` (e.g. portable, to compare with Eigen's results) and
/// returns the previous cap. A cap above what the CPU has gives the CPU's best. Process-wide.
inline GemmIsa set_gemm_isa(GemmIsa isa) {
  return static_cast<GemmIsa>(detail::gemm_isa_ceiling().exchange(static_cast<int>(isa)));
}

#if defined(FEC_HAS_SIMD_GEMM)
namespace simd_gemm {

inline constexpr index_t kKc = 256;  ///< depth chunk: one packed strip is kKc x kNr floats

/// Per-ISA tile: kMr rows by kNr columns of C in registers.
template <GemmIsa Isa>
struct Tile;
template <>
struct Tile<GemmIsa::avx512> {
  static constexpr index_t kMr = 12, kNr = 32, kMc = 144;
};
template <>
struct Tile<GemmIsa::avx2> {
  static constexpr index_t kMr = 6, kNr = 16, kMc = 144;
};

/// dst[q * ld_dst + r] = src[r * ld_src + q] for r < rows, q < cols: a transposing copy, 4 x 4
/// blocks through SSE (every x86-64 CPU has it), the rest element by element.
inline void transpose_copy(const float* src, index_t ld_src, index_t rows, index_t cols, float* dst, index_t ld_dst) {
  index_t r = 0;
  for (; r + 4 <= rows; r += 4) {
    index_t q = 0;
    for (; q + 4 <= cols; q += 4) {
      __m128 r0 = _mm_loadu_ps(src + r * ld_src + q), r1 = _mm_loadu_ps(src + (r + 1) * ld_src + q),
             r2 = _mm_loadu_ps(src + (r + 2) * ld_src + q), r3 = _mm_loadu_ps(src + (r + 3) * ld_src + q);
      _MM_TRANSPOSE4_PS(r0, r1, r2, r3);
      _mm_storeu_ps(dst + q * ld_dst + r, r0);
      _mm_storeu_ps(dst + (q + 1) * ld_dst + r, r1);
      _mm_storeu_ps(dst + (q + 2) * ld_dst + r, r2);
      _mm_storeu_ps(dst + (q + 3) * ld_dst + r, r3);
    }
    for (; q < cols; ++q)
      for (index_t i = r; i < r + 4; ++i) dst[q * ld_dst + i] = src[i * ld_src + q];
  }
  for (; r < rows; ++r)
    for (index_t q = 0; q < cols; ++q) dst[q * ld_dst + r] = src[r * ld_src + q];
}

/// Packs op(B)[k0 .. k0+kc, j0 .. j0+nr) (nr <= NR valid columns) into `dst`: kc rows of NR
/// floats, zeros past nr.
template <index_t NR>
void pack_b_strip(bool trans_b, const float* b, index_t ldb, index_t k0, index_t kc, index_t j0, index_t nr,
                  float* dst) {
  if (!trans_b) {
    for (index_t p = 0; p < kc; ++p) std::memcpy(dst + p * NR, b + (k0 + p) * ldb + j0, static_cast<std::size_t>(nr) * sizeof(float));
  } else {  // op(B)[p][j] = B[j][p]
    transpose_copy(b + j0 * ldb + k0, ldb, nr, kc, dst, NR);
  }
  if (nr < NR)
    for (index_t p = 0; p < kc; ++p)
      for (index_t j = nr; j < NR; ++j) dst[p * NR + j] = 0.0f;
}

/// Packs op(A)[i0 .. i0+mr, k0 .. k0+kc) (mr <= MR valid rows) into `dst`: kc columns of MR
/// floats; the slots past mr stay unset (the kernel for mr rows does not read them).
template <index_t MR>
void pack_a_panel(bool trans_a, const float* a, index_t lda, index_t i0, index_t mr, index_t k0, index_t kc,
                  float* dst) {
  if (!trans_a) {
    transpose_copy(a + i0 * lda + k0, lda, mr, kc, dst, MR);
  } else {  // op(A)[i][p] = A[p][i]
    for (index_t p = 0; p < kc; ++p) std::memcpy(dst + p * MR, a + (k0 + p) * lda + i0, static_cast<std::size_t>(mr) * sizeof(float));
  }
}

// How a micro-kernel merges alpha * (its tile) into C: C = t (beta 0), C = beta C + t (the
// first depth chunk), or C = C + t (later chunks), with t = alpha * tile.
enum class Merge : int { overwrite, scale, add };

/// dst[lanes in m] = merge(dst, alpha * acc).
__attribute__((target("avx512f"))) inline void merge_avx512(float* dst, __m512 acc, __mmask16 m, __m512 va, Merge merge,
                                                            __m512 vb) {
  __m512 t = _mm512_mul_ps(va, acc);
  if (merge == Merge::scale)
    t = _mm512_add_ps(_mm512_mul_ps(vb, _mm512_maskz_loadu_ps(m, dst)), t);
  else if (merge == Merge::add)
    t = _mm512_add_ps(_mm512_maskz_loadu_ps(m, dst), t);
  _mm512_mask_storeu_ps(dst, m, t);
}

__attribute__((target("avx2,fma"))) inline void merge_avx2(float* dst, __m256 acc, __m256i m, __m256 va, Merge merge,
                                                           __m256 vb) {
  __m256 t = _mm256_mul_ps(va, acc);
  if (merge == Merge::scale)
    t = _mm256_add_ps(_mm256_mul_ps(vb, _mm256_maskload_ps(dst, m)), t);
  else if (merge == Merge::add)
    t = _mm256_add_ps(_mm256_maskload_ps(dst, m), t);
  _mm256_maskstore_ps(dst, m, t);
}

/// AVX-512 micro-kernel: C[0..R, 0..nr) merged with alpha * sum_p pa[p][i] pb[p][j], for R <= 12
/// rows (the panel's valid ones: a short panel computes no padding rows) and nr <= 32
/// columns. pa: kc x 12 floats; pb: kc rows of 32 readable floats, ldpb apart (32 for a packed
/// strip, ldb when the kernel reads a full strip of B in place).
template <int R>
__attribute__((target("avx512f"))) void kernel_avx512(index_t kc, const float* pa, const float* pb, index_t ldpb,
                                                      float* c, index_t ldc, index_t nr, float alpha, Merge merge,
                                                      float beta) {
  __m512 acc[R][2];
#pragma GCC unroll 12
  for (int i = 0; i < R; ++i) {
    acc[i][0] = _mm512_setzero_ps();
    acc[i][1] = _mm512_setzero_ps();
  }
  for (index_t p = 0; p < kc; ++p) {
    const __m512 b0 = _mm512_loadu_ps(pb + p * ldpb), b1 = _mm512_loadu_ps(pb + p * ldpb + 16);
    const float* ap = pa + p * 12;
#pragma GCC unroll 12
    for (int i = 0; i < R; ++i) {
      const __m512 ai = _mm512_set1_ps(ap[i]);
      acc[i][0] = _mm512_fmadd_ps(ai, b0, acc[i][0]);
      acc[i][1] = _mm512_fmadd_ps(ai, b1, acc[i][1]);
    }
  }
  const __mmask16 m0 = nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nr) - 1u);
  const __mmask16 m1 = nr >= 32 ? __mmask16(0xFFFF) : nr > 16 ? __mmask16((1u << (nr - 16)) - 1u) : __mmask16(0);
  const __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
#pragma GCC unroll 12
  for (int i = 0; i < R; ++i) {  // constant indices into acc once unrolled: it stays in registers
    merge_avx512(c + i * ldc, acc[i][0], m0, va, merge, vb);
    if (m1) merge_avx512(c + i * ldc + 16, acc[i][1], m1, va, merge, vb);
  }
}

/// AVX2 + FMA micro-kernel: the same for R <= 6 rows and nr <= 16 columns; pa: kc x 6, pb:
/// kc rows of 16 floats, ldpb apart.
template <int R>
__attribute__((target("avx2,fma"))) void kernel_avx2(index_t kc, const float* pa, const float* pb, index_t ldpb,
                                                     float* c, index_t ldc, index_t nr, float alpha, Merge merge,
                                                     float beta) {
  __m256 acc[R][2];
#pragma GCC unroll 6
  for (int i = 0; i < R; ++i) {
    acc[i][0] = _mm256_setzero_ps();
    acc[i][1] = _mm256_setzero_ps();
  }
  for (index_t p = 0; p < kc; ++p) {
    const __m256 b0 = _mm256_loadu_ps(pb + p * ldpb), b1 = _mm256_loadu_ps(pb + p * ldpb + 8);
    const float* ap = pa + p * 6;
#pragma GCC unroll 6
    for (int i = 0; i < R; ++i) {
      const __m256 ai = _mm256_broadcast_ss(ap + i);
      acc[i][0] = _mm256_fmadd_ps(ai, b0, acc[i][0]);
      acc[i][1] = _mm256_fmadd_ps(ai, b1, acc[i][1]);
    }
  }
  // Lane l of a vector is stored when l < the columns left in it.
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i m0 = _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(std::min<index_t>(nr, 8))), lanes);
  const __m256i m1 = _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(std::max<index_t>(nr - 8, 0))), lanes);
  const __m256 va = _mm256_set1_ps(alpha), vb = _mm256_set1_ps(beta);
#pragma GCC unroll 6
  for (int i = 0; i < R; ++i) {
    merge_avx2(c + i * ldc, acc[i][0], m0, va, merge, vb);
    if (nr > 8) merge_avx2(c + i * ldc + 8, acc[i][1], m1, va, merge, vb);
  }
}

/// The micro-kernels of `Isa` for 1 .. kMr rows: entry r - 1 is the one for r rows.
template <GemmIsa Isa, std::size_t... I>
constexpr auto kernel_table(std::index_sequence<I...>) {
  if constexpr (Isa == GemmIsa::avx512)
    return std::array{&kernel_avx512<static_cast<int>(I) + 1>...};
  else
    return std::array{&kernel_avx2<static_cast<int>(I) + 1>...};
}

/// The micro-kernel for a panel's mr valid rows (1 <= mr <= kMr).
template <GemmIsa Isa>
void run_kernel(index_t kc, const float* pa, const float* pb, index_t ldpb, float* c, index_t ldc, index_t mr,
                index_t nr, float alpha, Merge merge, float beta) {
  static constexpr auto kernels = kernel_table<Isa>(std::make_index_sequence<Tile<Isa>::kMr>{});
  kernels[static_cast<std::size_t>(mr - 1)](kc, pa, pb, ldpb, c, ldc, nr, alpha, merge, beta);
}

/// Multiply-adds each thread must get before a product uses more than one: entering a
/// parallel region costs microseconds, about what a core spends on 2^20 multiply-adds.
inline constexpr double kMacsPerThread = double(1 << 21);

/// The most floats a depth chunk of op(B) may span (kKc rows, ldb apart) for its strips to be
/// read in place: a wider span's rows spread over too many pages for the kernel's strided reads.
inline constexpr double kInPlaceSpan = double(1 << 18);

/// Floats of op(A) [m, k] packed whole for `Isa` (pack_a_whole).
template <GemmIsa Isa>
std::size_t packed_a_floats(index_t m, index_t k) {
  constexpr index_t kMr = Tile<Isa>::kMr;
  return static_cast<std::size_t>(k * ((m + kMr - 1) / kMr) * kMr);
}

/// Packs all of op(A) [m, k] into dst (packed_a_floats floats), chunk-major: chunk q is the
/// ceil(m / kMr) panels of kc(q) x kMr and starts at q * kKc * panels * kMr.
template <GemmIsa Isa>
void pack_a_whole(bool trans_a, index_t m, index_t k, const float* a, index_t lda, float* dst) {
  constexpr index_t kMr = Tile<Isa>::kMr;
  const index_t panels = (m + kMr - 1) / kMr;
  for (index_t q = 0; q * kKc < k; ++q)
    for (index_t r = 0; r < panels; ++r) {
      const index_t kc = std::min(kKc, k - q * kKc);
      pack_a_panel<kMr>(trans_a, a, lda, r * kMr, std::min(kMr, m - r * kMr), q * kKc, kc,
                        dst + q * kKc * panels * kMr + r * kc * kMr);
    }
}

/// C = alpha op(A) op(B) + beta C (row-major, leading dimensions), k >= 1. With
/// `prepacked_a` (pack_a_whole's output for this op(A)), a and lda are not read.
template <GemmIsa Isa>
void gemm_direct(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, float alpha, const float* a,
                 index_t lda, const float* b, index_t ldb, float beta, float* c, index_t ldc,
                 const float* prepacked_a = nullptr) {
  constexpr index_t kMr = Tile<Isa>::kMr, kNr = Tile<Isa>::kNr, kMcMax = Tile<Isa>::kMc;
  const index_t strips = (n + kNr - 1) / kNr, panels = (m + kMr - 1) / kMr, chunks = (k + kKc - 1) / kKc;
  const auto chunk_depth = [&](index_t q) { return std::min(kKc, k - q * kKc); };
  // Row blocks of at most kMcMax rows, as even as whole panels allow.
  const index_t row_blocks = (m + kMcMax - 1) / kMcMax;
  const index_t mc = ((m + row_blocks - 1) / row_blocks + kMr - 1) / kMr * kMr;
  // Tasks: a row block by a group of strips, at least kMinTasks where the shape allows; the
  // cut depends on the shape only. Inside a task the depth chunks go in order; per chunk,
  // each strip (kKc x kNr floats) stays in L1 while the block's panels of op(A) stream from L2.
  constexpr index_t kMinTasks = 16;
  const index_t groups = std::min(strips, (kMinTasks + row_blocks - 1) / row_blocks);
  const index_t group_strips = (strips + groups - 1) / groups;
  const index_t col_groups = (strips + group_strips - 1) / group_strips, tasks = row_blocks * col_groups;
  // op(B) is packed once, shared by all threads, chunk-major: chunk q is `strips` strips of
  // kc(q) x kNr and starts at q * kKc * strips * kNr. op(A) is packed by each thread for its
  // own tasks (below).
  float* packed_b = fec::detail::thread_scratch<float>(fec::detail::ScratchSlot::gemm_shared_lhs,
                                                       static_cast<std::size_t>(k * strips * kNr));
  // With one row block, each strip is read by the block's panels one after another, once per
  // depth chunk; a non-transposed op(B)'s full strips are then read in place (kNr floats a
  // row, ldb apart) rather than packed, which at small sizes costs a good part of the product.
  // The partial last strip is still packed. Same values read, so the same bits.
  const bool b_in_place = !trans_b && row_blocks == 1 && double(std::min(k, kKc)) * double(ldb) <= kInPlaceSpan;
  const auto strip_in_place = [&](index_t s) { return b_in_place && (s + 1) * kNr <= n; };
  const bool packs_b = !b_in_place || n % kNr != 0;
  const Merge first = beta == 0.0f ? Merge::overwrite : beta == 1.0f ? Merge::add : Merge::scale;
  const double macs = double(m) * double(n) * double(k);
  const int threads = static_cast<int>(
      std::clamp<double>(std::min<double>(num_threads(), macs / kMacsPerThread), 1.0, double(tasks)));
  // One region for both phases (packing, then the tasks), a barrier between them.
  parallel_region(threads, [&](int t, int nt) {
    const index_t b_items = chunks * strips;
    for (index_t i = b_items * t / nt, end = b_items * (t + 1) / nt; i < end; ++i) {
      const index_t q = i / strips, s = i % strips, kc = chunk_depth(q);
      if (strip_in_place(s)) continue;
      pack_b_strip<kNr>(trans_b, b, ldb, q * kKc, kc, s * kNr, std::min(kNr, n - s * kNr),
                        packed_b + q * kKc * strips * kNr + s * kc * kNr);
    }
    if (nt > 1 && packs_b) parallel_barrier();
    // This thread's tasks, a row block at a time: per depth chunk, the block's panels of
    // op(A) are packed just before use (mc x kKc floats, in L2) unless prepacked, then every
    // task of the block in this thread's range runs that chunk.
    float* own = prepacked_a ? nullptr
                             : fec::detail::thread_scratch<float>(fec::detail::ScratchSlot::gemm_packing,
                                                                  static_cast<std::size_t>(mc * kKc));
    const index_t t1 = tasks * (t + 1) / nt;
    for (index_t task0 = tasks * t / nt; task0 < t1;) {
      const index_t block = task0 / col_groups, task1 = std::min(t1, (block + 1) * col_groups);
      const index_t i0 = block * mc, rows = std::min(mc, m - i0);
      for (index_t q = 0; q < chunks; ++q) {
        const index_t kc = chunk_depth(q);
        const Merge merge = q == 0 ? first : Merge::add;
        const float* pa = prepacked_a ? prepacked_a + q * kKc * panels * kMr + (i0 / kMr) * kc * kMr : own;
        if (!prepacked_a)
          for (index_t ir = 0; ir < rows; ir += kMr)
            pack_a_panel<kMr>(trans_a, a, lda, i0 + ir, std::min(kMr, rows - ir), q * kKc, kc, own + (ir / kMr) * kc * kMr);
        for (index_t task = task0; task < task1; ++task) {
          const index_t s0 = (task % col_groups) * group_strips, s1 = std::min(strips, s0 + group_strips);
          for (index_t s = s0; s < s1; ++s) {
            const index_t j0 = s * kNr, nr = std::min(kNr, n - j0);
            const bool in_place = strip_in_place(s);
            const float* pb = in_place ? b + q * kKc * ldb + j0 : packed_b + q * kKc * strips * kNr + s * kc * kNr;
            const index_t ldpb = in_place ? ldb : kNr;
            for (index_t ir = 0; ir < rows; ir += kMr)
              run_kernel<Isa>(kc, pa + (ir / kMr) * kc * kMr, pb, ldpb, c + (i0 + ir) * ldc + j0, ldc,
                              std::min(kMr, rows - ir), nr, alpha, merge, beta);
          }
        }
      }
      task0 = task1;
    }
  });
}

/// Whether gemm() below runs gemm_direct for this shape (rather than the transposed route).
template <GemmIsa Isa>
bool runs_direct(index_t m, index_t n) {
  return 2 * n >= Tile<Isa>::kNr || m < 2 * n;
}

/// gemm_direct, except that a C with fewer columns than half a tile (the output layer of a
/// policy: n = 6) is computed as its transpose C^T = op(B)^T op(A)^T into scratch and then
/// merged, so that the tile's columns run along m instead of being mostly padding.
template <GemmIsa Isa>
void gemm(bool trans_a, bool trans_b, index_t m, index_t n, index_t k, float alpha, const float* a, index_t lda,
          const float* b, index_t ldb, float beta, float* c, index_t ldc) {
  if (runs_direct<Isa>(m, n)) {
    gemm_direct<Isa>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
    return;
  }
  float* ct = fec::detail::thread_scratch<float>(fec::detail::ScratchSlot::gemm_transposed_out,
                                                 static_cast<std::size_t>(n * m));
  gemm_direct<Isa>(!trans_b, !trans_a, n, m, k, alpha, b, ldb, a, lda, 0.0f, ct, m);
  for (index_t i = 0; i < m; ++i) {
    float* ci = c + i * ldc;
    if (beta == 0.0f)
      for (index_t j = 0; j < n; ++j) ci[j] = ct[j * m + i];
    else
      for (index_t j = 0; j < n; ++j) ci[j] = beta * ci[j] + ct[j * m + i];
  }
}

}  // namespace simd_gemm
#endif  // FEC_HAS_SIMD_GEMM

namespace detail {

/// Runs C = alpha op(A) op(B) + beta C through fec's SIMD kernel for `isa` (not portable)
/// and returns true, or returns false when this build has no SIMD kernel.
inline bool simd_sgemm(GemmIsa isa, bool trans_a, bool trans_b, index_t m, index_t n, index_t k, float alpha,
                       const float* a, index_t lda, const float* b, index_t ldb, float beta, float* c, index_t ldc) {
#if defined(FEC_HAS_SIMD_GEMM)
  if (isa == GemmIsa::avx512)
    simd_gemm::gemm<GemmIsa::avx512>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  else if (isa == GemmIsa::avx2)
    simd_gemm::gemm<GemmIsa::avx2>(trans_a, trans_b, m, n, k, alpha, a, lda, b, ldb, beta, c, ldc);
  else
    return false;
  return true;
#else
  (void)isa, (void)trans_a, (void)trans_b, (void)m, (void)n, (void)k, (void)alpha, (void)a, (void)lda, (void)b,
      (void)ldb, (void)beta, (void)c, (void)ldc;
  return false;
#endif
}

}  // namespace detail
}  // namespace fec::kernels
