// Compiler portability: one macro marks functions that run on host and device.
#pragma once

#if defined(__CUDACC__)
#define GROVE_HD __host__ __device__ __forceinline__
#define GROVE_DEVICE_CODE 1
#else
#define GROVE_HD inline
#define GROVE_DEVICE_CODE 0
#endif

#if defined(__CUDA_ARCH__)
#define GROVE_ON_DEVICE 1
#else
#define GROVE_ON_DEVICE 0
#endif
