cmake_minimum_required(VERSION 3.25)
project(ejecta VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(EJECTA_SANITIZE "Build everything with AddressSanitizer and UBSan" OFF)
option(EJECTA_BUILD_TESTS "Build the GoogleTest suite" ON)
option(EJECTA_BUILD_BENCH "Build the Google Benchmark programs" ON)
# The DEM engine's pair loop is compiled for the build machine's CPU (FMA, AVX-512 where present):
# 9-16 % more particle-steps/s (bench/dem_bench, README). Its results then differ from a generic
# build's at round-off (fused multiply-adds); a run stays deterministic for one binary. OFF for a
# binary that must run on other CPUs.
option(EJECTA_NATIVE_DEM "Compile the DEM engine with -march=native" ON)

add_compile_options(-Wall -Wextra)
if(EJECTA_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs videoio)
find_package(PkgConfig REQUIRED)
pkg_check_modules(FFTW3 REQUIRED IMPORTED_TARGET fftw3)
find_package(Ceres 2 REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(tomlplusplus REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(OpenMP REQUIRED)
find_package(ZLIB REQUIRED)
find_package(TIFF REQUIRED)  # frames.cpp reads TIFF stacks page by page through libtiff

# The library: one source per stage in src/, the DEM in src/dem/, the report pages in src/report/,
# public headers in include/ejecta/.
file(GLOB EJECTA_LIB_SOURCES CONFIGURE_DEPENDS src/*.cpp src/dem/*.cpp src/rays/*.cpp src/report/*.cpp)
add_library(ejecta STATIC ${EJECTA_LIB_SOURCES})
target_include_directories(ejecta PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ejecta
  PUBLIC ${OpenCV_LIBS} Eigen3::Eigen nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus
         OpenMP::OpenMP_CXX
  PRIVATE PkgConfig::FFTW3 Ceres::ceres ZLIB::ZLIB TIFF::TIFF)
target_include_directories(ejecta PUBLIC ${OpenCV_INCLUDE_DIRS})
# The script of `setup --html`'s check page (src/setup_page.js), embedded in the library at build
# time as the string kSetupPageJs; editing the script reconfigures.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/src/setup_page.js EJECTA_SETUP_PAGE_JS)
file(CONFIGURE OUTPUT ${CMAKE_BINARY_DIR}/generated/setup_page_js.hpp
  CONTENT "// Generated from src/setup_page.js by CMakeLists.txt.\n#pragma once\nnamespace ejecta {\ninline constexpr const char* kSetupPageJs = R\"js(${EJECTA_SETUP_PAGE_JS})js\";\n}\n")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS src/setup_page.js)
target_include_directories(ejecta PRIVATE ${CMAKE_BINARY_DIR}/generated)
target_compile_definitions(ejecta PUBLIC EJECTA_VERSION="${PROJECT_VERSION}")
# The pair forces are evaluated in vectorised batches (pair_forces.cpp evaluate_batch): sqrt must
# not set errno for that loop to vectorise (nothing in the engine reads errno). The engine's files
# (those that include src/dem/system_impl.hpp, which refuses to compile without
# EJECTA_DEM_ENGINE) share the options, so that a step computes the same wherever its code lies.
set(EJECTA_DEM_OPTIONS -fno-math-errno)
if(EJECTA_NATIVE_DEM)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native EJECTA_HAS_MARCH_NATIVE)
  if(EJECTA_HAS_MARCH_NATIVE)
    list(APPEND EJECTA_DEM_OPTIONS -march=native)
  endif()
endif()
set(EJECTA_DEM_ENGINE_SOURCES src/dem/system.cpp src/dem/pair_forces.cpp src/dem/neighbours.cpp
    src/dem/time_step.cpp src/dem/run_loop.cpp src/dem/diagnostics.cpp src/dem/restart.cpp)
set_source_files_properties(${EJECTA_DEM_ENGINE_SOURCES} PROPERTIES
  COMPILE_OPTIONS "${EJECTA_DEM_OPTIONS}" COMPILE_DEFINITIONS EJECTA_DEM_ENGINE)
# Figures and reports (src/plot.cpp): PLplot with its cairo (PNG) and SVG drivers.
pkg_check_modules(PLPLOT REQUIRED IMPORTED_TARGET plplot-c++)
target_link_libraries(ejecta PRIVATE PkgConfig::PLPLOT)

# The CLI: thin sub-commands that parse, call the library, write. Each src/cli/*.cpp registers
# itself, so the sources are linked into the executable directly (not through an archive).
file(GLOB EJECTA_CLI_SOURCES CONFIGURE_DEPENDS src/cli/*.cpp)
add_executable(ejecta_cli ${EJECTA_CLI_SOURCES})
set_target_properties(ejecta_cli PROPERTIES OUTPUT_NAME ejecta RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(ejecta_cli PRIVATE ejecta CLI11::CLI11)

# The coverage study of theta_c's error bars on grainy curtains (tools/coverage_study.cpp,
# docs/validation.md "Error bars on grainy curtains").
add_executable(coverage_study tools/coverage_study.cpp)
set_target_properties(coverage_study PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(coverage_study PRIVATE ejecta)
target_compile_definitions(coverage_study PRIVATE EJECTA_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}")

if(EJECTA_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB EJECTA_TEST_SOURCES CONFIGURE_DEPENDS tests/*_test.cpp)
  foreach(src ${EJECTA_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ejecta GTest::gtest GTest::gtest_main)
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    # GCC 12's -Wrestrict misfires on std::string operator+ inlined at -O2 (GCC bug 105329).
    target_compile_options(${name} PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
    target_compile_definitions(${name} PRIVATE
      EJECTA_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
      EJECTA_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
      EJECTA_CLI="$<TARGET_FILE:ejecta_cli>")
    add_dependencies(${name} ejecta_cli)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR} PROPERTIES TIMEOUT 900)
  endforeach()
  # The report in a real browser (tests/browser/screenshot.sh), only where chromium is installed.
  find_program(CHROMIUM chromium)
  if(CHROMIUM)
    add_test(NAME browser_report
      COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/browser/screenshot.sh --ejecta $<TARGET_FILE:ejecta_cli>
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
    set_tests_properties(browser_report PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
    # The check page of `setup --html` (tests/browser/setup_page.sh): loads, draws, drags.
    add_test(NAME browser_setup_page
      COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/browser/setup_page.sh $<TARGET_FILE:ejecta_cli>
      WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR})
    set_tests_properties(browser_setup_page PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 120)
  endif()
endif()

if(EJECTA_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB EJECTA_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
  foreach(src ${EJECTA_BENCH_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_link_libraries(${name} PRIVATE ejecta benchmark::benchmark)
    target_compile_definitions(${name} PRIVATE
      EJECTA_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}"
      EJECTA_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
      EJECTA_CLI="$<TARGET_FILE:ejecta_cli>")
    set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
  endforeach()
endif()
