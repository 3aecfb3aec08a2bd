find_package(GTest REQUIRED)
include(GoogleTest)

set(GROVE_TEST_SOURCES
  test_morton_karras.cpp
  test_build.cpp
  test_traverse.cpp
  test_rays_scenes.cpp
  test_io.cpp)
if(GROVE_HAVE_CUDA)
  list(APPEND GROVE_TEST_SOURCES test_cuda_build.cpp test_cuda_trace.cpp)
endif()

add_executable(grove_tests ${GROVE_TEST_SOURCES})
target_link_libraries(grove_tests PRIVATE grove GTest::gtest_main LibLZMA::LibLZMA)
target_compile_options(grove_tests PRIVATE ${GROVE_HOST_FLAGS})
gtest_discover_tests(grove_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)

# The CLI: bad input gives a message and exit code 1 or 2, never a crash.
add_test(NAME cli_errors COMMAND ${CMAKE_COMMAND} -DGROVE=$<TARGET_FILE:grove_cli>
  -DWORK=${CMAKE_CURRENT_BINARY_DIR}/cli -P ${CMAKE_CURRENT_SOURCE_DIR}/cli_errors.cmake)
# The 8-wide collapse from the CLI on the embedded default scene, with both structural checks.
add_test(NAME cli_build_cwbvh COMMAND grove_cli build --builder sah --cwbvh --validate --device cpu)
set_tests_properties(cli_build_cwbvh PROPERTIES PASS_REGULAR_EXPRESSION "cwbvh check  ok" TIMEOUT 120)
# The SIMT cost model runs end to end on a generated scene (its figures are not checked).
add_test(NAME warp_model COMMAND grove_warp_model terrain:20000 --width 64 --height 32 --every 1)
set_tests_properties(warp_model PROPERTIES PASS_REGULAR_EXPRESSION "diffuse +afra, 4-entry cache" TIMEOUT 120)
add_test(NAME agree COMMAND grove_agree terrain:20000 --width 64 --height 48 --spp 4)
set_tests_properties(agree PROPERTIES PASS_REGULAR_EXPRESSION "all kernels agree" TIMEOUT 120)

# The benchmark study (bench/): the Python side needs numpy, scipy, matplotlib, pytest and
# jsonschema in GROVE_PYTHON (the Makefile's python-deps makes .venv and passes it).
execute_process(COMMAND ${GROVE_PYTHON} -c "import numpy, scipy, matplotlib, pytest, jsonschema"
  RESULT_VARIABLE grove_python_ok OUTPUT_QUIET ERROR_QUIET)
if(NOT grove_python_ok EQUAL 0)
  message(WARNING "grove: '${GROVE_PYTHON}' lacks numpy, scipy, matplotlib, pytest or jsonschema, so the "
    "study_quick and python_study tests will fail: run `make python-deps` and configure with "
    "-DGROVE_PYTHON=${PROJECT_SOURCE_DIR}/.venv/bin/python3")
endif()

# quick.toml through the CLI on the CPU, the checker on its results, the report from them.
add_test(NAME study_quick COMMAND ${CMAKE_COMMAND} -DGROVE=$<TARGET_FILE:grove_cli> -DPYTHON=${GROVE_PYTHON}
  -DSOURCE=${PROJECT_SOURCE_DIR} -DWORK=${CMAKE_CURRENT_BINARY_DIR}/study
  -P ${CMAKE_CURRENT_SOURCE_DIR}/study_quick.cmake)
# Alone on the machine: its one-minute promise is for a 2-core CPU, not one shared with ctest -j.
set_tests_properties(study_quick PROPERTIES TIMEOUT 180 RUN_SERIAL TRUE)

# The Python tests: statistics, the results checker (and every committed results file), the
# report, and the study CLI's errors.
add_test(NAME python_study COMMAND ${GROVE_PYTHON} -m pytest -q -p no:cacheprovider bench/tests
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(python_study PROPERTIES TIMEOUT 600
  ENVIRONMENT "PYTHONPATH=${PROJECT_SOURCE_DIR}/bench;GROVE_BIN=$<TARGET_FILE:grove_cli>;MPLBACKEND=Agg;PYTHONDONTWRITEBYTECODE=1")
