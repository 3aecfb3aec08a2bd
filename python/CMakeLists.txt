# grove._grove: the nanobind module behind the Python package in python/grove.
#
# pip install . (scikit-build-core, see pyproject.toml) installs it into the grove package. A
# normal CMake build with -DGROVE_PYTHON_MODULE=ON writes it to <build>/python/_grove*.so, and
# the python_tests ctest entry imports it from there with PYTHONPATH=<build>/python:python.

# The interpreter: scikit-build-core passes Python_EXECUTABLE; a normal build takes
# -DPython_EXECUTABLE=..., or an absolute GROVE_PYTHON (the study tools' interpreter).
if(NOT DEFINED Python_EXECUTABLE AND DEFINED GROVE_PYTHON AND IS_ABSOLUTE "${GROVE_PYTHON}"
   AND EXISTS "${GROVE_PYTHON}")
  set(Python_EXECUTABLE "${GROVE_PYTHON}")
endif()
find_package(Python 3.9 COMPONENTS Interpreter Development.Module REQUIRED)

execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_VARIABLE GROVE_NANOBIND_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE GROVE_NANOBIND_RC
  ERROR_QUIET)
if(NOT GROVE_NANOBIND_RC EQUAL 0)
  message(FATAL_ERROR "nanobind is not installed for ${Python_EXECUTABLE} (pip install nanobind)")
endif()
list(APPEND CMAKE_PREFIX_PATH "${GROVE_NANOBIND_DIR}")
find_package(nanobind CONFIG REQUIRED)
message(STATUS "grove: Python module for ${Python_EXECUTABLE} (${Python_VERSION}), nanobind ${nanobind_VERSION}")

# Device-side glue (ray packing, hit unpacking, checks) is plain CUDA, kept apart from the
# nanobind sources so that nanobind's flags never reach nvcc.
if(GROVE_HAVE_CUDA)
  add_library(grove_py_cuda STATIC src/glue_cuda.cu)
  target_link_libraries(grove_py_cuda PRIVATE grove)
  target_compile_options(grove_py_cuda PRIVATE
    $<$<COMPILE_LANGUAGE:CUDA>:--expt-relaxed-constexpr -lineinfo -Xcompiler=-ffp-contract=off>)
endif()

nanobind_add_module(_grove NB_STATIC NOMINSIZE src/grove_py.cpp src/glue_cpu.cpp)
target_link_libraries(_grove PRIVATE grove)
if(GROVE_HAVE_CUDA)
  target_link_libraries(_grove PRIVATE grove_py_cuda)
endif()
target_compile_options(_grove PRIVATE ${GROVE_HOST_FLAGS})

if(SKBUILD)
  install(TARGETS _grove LIBRARY DESTINATION grove)
else()
  set_target_properties(_grove PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/python")
endif()

# The package's tests, against the module in this build tree and the CLI next to it.
if(GROVE_TESTS AND TARGET grove_cli)
  add_test(NAME python_tests
    COMMAND "${Python_EXECUTABLE}" -m pytest -q -p no:cacheprovider "${CMAKE_CURRENT_SOURCE_DIR}/tests"
    WORKING_DIRECTORY "${CMAKE_SOURCE_DIR}")
  set_tests_properties(python_tests PROPERTIES TIMEOUT 1800
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python:${CMAKE_CURRENT_SOURCE_DIR};GROVE_CLI=$<TARGET_FILE:grove_cli>;GROVE_CI_PROFILE=1")
endif()
