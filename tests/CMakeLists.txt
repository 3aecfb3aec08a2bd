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
