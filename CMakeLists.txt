cmake_minimum_required(VERSION 3.25)
project(grove VERSION 0.1.0 LANGUAGES CXX)

set(GROVE_CUDA AUTO CACHE STRING "Build the CUDA backend: AUTO (when nvcc is found), ON or OFF")
set_property(CACHE GROVE_CUDA PROPERTY STRINGS AUTO ON OFF)
# pip install . (scikit-build-core sets SKBUILD) builds the library and the Python module only.
if(SKBUILD)
  set(GROVE_TOOLS_DEFAULT OFF)
else()
  set(GROVE_TOOLS_DEFAULT ON)
endif()
option(GROVE_TESTS "Build the tests" ${GROVE_TOOLS_DEFAULT})
option(GROVE_CLI "Build the grove command-line tool" ${GROVE_TOOLS_DEFAULT})
set(GROVE_PYTHON python3 CACHE STRING
  "Python with numpy, scipy, matplotlib, pytest and jsonschema: the study tests and grove report")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

include(CheckLanguage)
set(GROVE_HAVE_CUDA OFF)
if(GROVE_CUDA STREQUAL "ON" OR GROVE_CUDA STREQUAL "AUTO")
  check_language(CUDA)
  if(CMAKE_CUDA_COMPILER)
    if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
      set(CMAKE_CUDA_ARCHITECTURES 90)
    endif()
    enable_language(CUDA)
    # CMake 3.25 does not know nvcc's C++20 flag (nvcc has had it since CUDA 12): teach it.
    if(NOT DEFINED CMAKE_CUDA20_STANDARD_COMPILE_OPTION OR CMAKE_CUDA20_STANDARD_COMPILE_OPTION STREQUAL "")
      set(CMAKE_CUDA20_STANDARD_COMPILE_OPTION "-std=c++20")
      set(CMAKE_CUDA20_EXTENSION_COMPILE_OPTION "-std=c++20")
    endif()
    set(CMAKE_CUDA_STANDARD 20)
    set(CMAKE_CUDA_STANDARD_REQUIRED ON)
    find_package(CUDAToolkit REQUIRED)
    set(GROVE_HAVE_CUDA ON)
  elseif(GROVE_CUDA STREQUAL "ON")
    message(FATAL_ERROR "GROVE_CUDA=ON but no CUDA compiler was found")
  endif()
endif()
message(STATUS "grove: CUDA backend ${GROVE_HAVE_CUDA}")

find_package(TBB REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
if(GROVE_CLI)
  find_package(CLI11 REQUIRED)
endif()
find_package(tinyobjloader REQUIRED)
find_package(LibLZMA REQUIRED)
if(GROVE_CLI)
  find_package(tomlplusplus REQUIRED)  # study files (grove bench --study)
endif()
# Debian's libstb-dev: headers under stb/ and the implementations in libstb.
find_path(STB_INCLUDE_DIR stb/stb_image_write.h REQUIRED)
find_library(STB_LIBRARY NAMES stb PATH_SUFFIXES x86_64-linux-gnu aarch64-linux-gnu REQUIRED)
add_library(grove_stb INTERFACE)
target_include_directories(grove_stb INTERFACE ${STB_INCLUDE_DIR})
target_link_libraries(grove_stb INTERFACE ${STB_LIBRARY})
find_package(Threads REQUIRED)

# Host code must not fuse multiply-adds: ray generation and Morton codes are bit-identical
# between the backends (device code uses explicitly rounded intrinsics there).
set(GROVE_HOST_FLAGS -ffp-contract=off -Wall -Wextra)

add_library(grove_core INTERFACE)
target_include_directories(grove_core INTERFACE
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>)

add_library(grove
  src/cpu/lbvh.cpp
  src/cpu/sah.cpp
  src/cpu/sbvh.cpp
  src/cpu/ploc.cpp
  src/cpu/bvh_util.cpp
  src/cpu/trace.cpp
  src/cpu/bvh4.cpp
  src/cpu/mtbvh.cpp
  src/cpu/cwbvh.cpp
  src/cpu/rays.cpp
  src/cpu/api.cpp
  src/io/ply.cpp
  src/io/obj.cpp
  src/io/inst.cpp
  src/io/file.cpp
  src/io/image.cpp
  src/io/scene.cpp
  src/io/generators.cpp
  src/io/binary.cpp)
target_link_libraries(grove PUBLIC grove_core TBB::tbb Threads::Threads
  PRIVATE fmt::fmt nlohmann_json::nlohmann_json tinyobjloader::tinyobjloader LibLZMA::LibLZMA grove_stb)
target_compile_options(grove PRIVATE $<$<COMPILE_LANGUAGE:CXX>:${GROVE_HOST_FLAGS}>)
target_compile_definitions(grove PUBLIC GROVE_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")

if(GROVE_HAVE_CUDA)
  file(GLOB GROVE_CUDA_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/cuda/*.cu)
  target_sources(grove PRIVATE ${GROVE_CUDA_SOURCES})
  target_link_libraries(grove PUBLIC CUDA::cudart)
  target_compile_definitions(grove PUBLIC GROVE_WITH_CUDA=1)
  target_compile_options(grove PRIVATE
    $<$<COMPILE_LANGUAGE:CUDA>:--expt-relaxed-constexpr --extended-lambda -lineinfo -Xcompiler=-ffp-contract=off>)
  set_target_properties(grove PROPERTIES CUDA_SEPARABLE_COMPILATION OFF)
  # The trace kernels once more with the other device forms (intersect.hpp, trace_aila.cu,
  # warp_launch.cuh: the host's box and triangle forms, the branching step, a register cap),
  # compiled but not linked: a variant that does not build fails here and not on the device
  # (scripts/gpu-check variants).
  option(GROVE_CUDA_VARIANTS "Also compile the trace kernels' device variants (not linked)" ON)
  if(GROVE_CUDA_VARIANTS)
    add_library(grove_trace_variants OBJECT src/cuda/trace_aila.cu src/cuda/trace_afra.cu src/cuda/trace_hapala.cu
      src/cuda/trace_ylitie.cu src/cuda/trace_binder.cu src/cuda/trace_packet.cu src/cuda/trace_bvh4.cu
      src/cuda/trace_hachisuka.cu)
    target_link_libraries(grove_trace_variants PRIVATE grove_core CUDA::cudart fmt::fmt)
    target_compile_definitions(grove_trace_variants PRIVATE GROVE_WITH_CUDA=1 GROVE_BOX_FMA=0 GROVE_TRI_ROWS=0
      GROVE_BRANCHLESS_STEP=0 GROVE_TRACE_MIN_BLOCKS=9)
    target_compile_options(grove_trace_variants PRIVATE
      --expt-relaxed-constexpr --extended-lambda -Xcompiler=-ffp-contract=off)
  endif()
else()
  target_sources(grove PRIVATE src/cpu/no_cuda.cpp)
  target_compile_definitions(grove PUBLIC GROVE_WITH_CUDA=0)
endif()

if(GROVE_CLI)
  add_executable(grove_cli tools/grove.cpp tools/bench.cpp tools/study.cpp)
  if(GROVE_HAVE_CUDA)
    target_sources(grove_cli PRIVATE tools/bench_cuda.cpp)
  else()
    target_sources(grove_cli PRIVATE tools/bench_nocuda.cpp)
  endif()
  set_target_properties(grove_cli PROPERTIES OUTPUT_NAME grove)
  target_link_libraries(grove_cli PRIVATE grove fmt::fmt nlohmann_json::nlohmann_json CLI11::CLI11
    tomlplusplus::tomlplusplus)
  target_compile_definitions(grove_cli PRIVATE GROVE_PYTHON_DEFAULT="${GROVE_PYTHON}")
  target_compile_options(grove_cli PRIVATE ${GROVE_HOST_FLAGS})
  # A SIMT cost model of the traversal shapes (bench/analysis): counts on the CPU, no GPU.
  add_executable(grove_warp_model bench/analysis/warp_model.cpp)
  target_link_libraries(grove_warp_model PRIVATE grove CLI11::CLI11)
  target_compile_options(grove_warp_model PRIVATE ${GROVE_HOST_FLAGS})
  # The full-size agreement check of the CPU kernels (bench/analysis/agree.cpp).
  add_executable(grove_agree bench/analysis/agree.cpp)
  target_link_libraries(grove_agree PRIVATE grove CLI11::CLI11)
  target_compile_options(grove_agree PRIVATE ${GROVE_HOST_FLAGS})
endif()

if(GROVE_TESTS)
  if(NOT GROVE_CLI)
    message(FATAL_ERROR "GROVE_TESTS needs GROVE_CLI: the CLI tests run the grove binary")
  endif()
  enable_testing()
  add_subdirectory(tests)
endif()

# libFuzzer harnesses for the mesh parsers (tests/fuzz/README.md): clang only, off by default.
option(GROVE_FUZZ "Build the parser fuzzers grove_fuzz_ply, _inst and _obj (clang)" OFF)
if(GROVE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "GROVE_FUZZ needs clang (libFuzzer): CXX=clang++")
  endif()
  foreach(p ply inst obj)
    add_executable(grove_fuzz_${p} tests/fuzz/fuzz_parsers.cpp
      src/io/ply.cpp src/io/inst.cpp src/io/obj.cpp src/io/file.cpp)
    string(TOUPPER ${p} P)
    target_compile_definitions(grove_fuzz_${p} PRIVATE GROVE_FUZZ_${P}=1)
    target_compile_options(grove_fuzz_${p} PRIVATE -g -O1 -fsanitize=fuzzer,address,undefined
      -fno-sanitize-recover=undefined)
    target_link_options(grove_fuzz_${p} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_libraries(grove_fuzz_${p} PRIVATE grove_core TBB::tbb Threads::Threads
      tinyobjloader::tinyobjloader LibLZMA::LibLZMA)
  endforeach()
endif()

# The Python package grove (python/): pip install . turns the module on through pyproject.toml;
# a normal build takes -DGROVE_PYTHON_MODULE=ON (make test does, against .venv).
option(GROVE_PYTHON_MODULE "Build the Python module grove._grove (needs nanobind)" OFF)
if(GROVE_PYTHON_MODULE)
  add_subdirectory(python)
endif()
