#pragma once
// Compiler hints for the few hand-written hot loops (the Winograd transforms, the resampler), in one
// place.
//
// TRIG_SIMD_CLONES: the function gets an AVX2 clone next to the default one, chosen at load time
// (ifunc) where the CPU has AVX2. GCC on x86-64 only, and not under the sanitizers, whose runtimes
// and ifunc resolvers do not mix (the clang build is the sanitizer build).
// TRIG_NO_ALIAS_LOOP: the next loop's pointers do not alias (so it vectorises without run-time checks).

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_ADDRESS__) && \
    !defined(__SANITIZE_UNDEFINED__)
#define TRIG_SIMD_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define TRIG_SIMD_CLONES
#endif

#if defined(__clang__)
#define TRIG_NO_ALIAS_LOOP _Pragma("clang loop vectorize(assume_safety)")
#elif defined(__GNUC__)
#define TRIG_NO_ALIAS_LOOP _Pragma("GCC ivdep")
#else
#define TRIG_NO_ALIAS_LOOP
#endif
