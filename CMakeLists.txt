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
find_package(PNG REQUIRED)   # png_file.cpp reads and writes PNG through libpng
pkg_check_modules(LIBDEFLATE REQUIRED IMPORTED_TARGET libdeflate)  # and inflates frames with it

# The library: one static target per layer, each with its folder src/LAYER/ and its public headers
# include/ejecta/LAYER/. The link dependencies are the architecture:
#
#   core      errors, the TOML reader, atomic files, statistics, JSON and text helpers
#   stages    the measurement stages: frames (folders, video, TIFF, .cine, .mraw; provenance of a
#             frame source), geometry, profile, spectrum, fit          <- core
#   dem       the DEM engine and its scenes                             <- core
#   analysis  the analysis driver, the particle analysis, crater-ray maps, launch statistics of
#             DEM snapshots                                            <- stages, dem
#   io        shot.toml in, results out; setup (a shot.toml from frames); batch <- analysis
#   render    synthetic curtains (analytic, from particles, grainy)     <- io
#   studies   trade-offs, the coverage study, the emergence study       <- render
#   report    figures and the HTML reports                              <- studies
#
# A layer sees only its own headers and those of the layers it links: each target's include
# directory is a folder of the build tree holding one link, ejecta/LAYER -> include/ejecta/LAYER,
# and the others reach it only through the link dependencies (PUBLIC). An #include against the
# layering (a DEM file including an analysis header) then fails to compile: "No such file".
# `ejecta` (INTERFACE) is all of them, for the CLI, tests, benchmarks and tools.
# The layers from the bottom (each one's target is ejecta_<layer>).
set(EJECTA_LAYERS core stages dem analysis io render studies report)
function(ejecta_layer layer)
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/${layer}/*.cpp)
  add_library(ejecta_${layer} STATIC ${sources})
  set(root ${CMAKE_BINARY_DIR}/layers/${layer})
  file(MAKE_DIRECTORY ${root}/ejecta)
  file(CREATE_LINK ${CMAKE_CURRENT_SOURCE_DIR}/include/ejecta/${layer} ${root}/ejecta/${layer}
       SYMBOLIC)
  target_include_directories(ejecta_${layer} PUBLIC ${root})
endfunction()

ejecta_layer(core)
target_link_libraries(ejecta_core PUBLIC nlohmann_json::nlohmann_json tomlplusplus::tomlplusplus)
target_compile_definitions(ejecta_core PUBLIC EJECTA_VERSION="${PROJECT_VERSION}")

ejecta_layer(stages)
target_link_libraries(ejecta_stages PUBLIC ejecta_core opencv_core opencv_imgproc
                      PRIVATE Eigen3::Eigen PkgConfig::FFTW3 Ceres::ceres TIFF::TIFF PNG::PNG
                              PkgConfig::LIBDEFLATE
                      ${CMAKE_DL_LIBS})
target_include_directories(ejecta_stages PUBLIC ${OpenCV_INCLUDE_DIRS})
# OpenCV's readers (src/stages/opencv_module.hpp): videoio and imgcodecs, with FFmpeg, GStreamer
# and GDAL behind them, in a module of their own that the stages load when a video, or an image in
# a format other than PNG and TIFF, is opened, so that no command pays for loading them at
# start-up. It is built beside the executable, and the build folder is where a binary elsewhere
# (the Python module) finds it.
add_library(ejecta_opencv MODULE src/stages/opencv_plugin/opencv_codecs.cpp)
target_link_libraries(ejecta_opencv PRIVATE opencv_core opencv_imgcodecs opencv_videoio)
target_include_directories(ejecta_opencv PRIVATE ${OpenCV_INCLUDE_DIRS})
set_target_properties(ejecta_opencv PROPERTIES PREFIX "lib" OUTPUT_NAME ejecta_opencv
                      LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_compile_definitions(ejecta_stages PRIVATE EJECTA_OPENCV_MODULE_DIR="${CMAKE_BINARY_DIR}")
add_dependencies(ejecta_stages ejecta_opencv)

ejecta_layer(dem)
target_link_libraries(ejecta_dem PUBLIC ejecta_core OpenMP::OpenMP_CXX PRIVATE ZLIB::ZLIB)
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

ejecta_layer(analysis)
target_link_libraries(ejecta_analysis PUBLIC ejecta_stages ejecta_dem PRIVATE ZLIB::ZLIB)

ejecta_layer(io)
target_link_libraries(ejecta_io PUBLIC ejecta_analysis)
# The script of `setup --html`'s check page (src/io/setup_page.js), embedded in the io layer at
# build time as the string kSetupPageJs; editing the script reconfigures.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/src/io/setup_page.js EJECTA_SETUP_PAGE_JS)
file(CONFIGURE OUTPUT ${CMAKE_BINARY_DIR}/generated/setup_page_js.hpp
  CONTENT "// Generated from src/io/setup_page.js by CMakeLists.txt.\n#pragma once\nnamespace ejecta {\ninline constexpr const char* kSetupPageJs = R\"js(${EJECTA_SETUP_PAGE_JS})js\";\n}\n")
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS src/io/setup_page.js)
target_include_directories(ejecta_io PRIVATE ${CMAKE_BINARY_DIR}/generated)

ejecta_layer(render)
target_link_libraries(ejecta_render PUBLIC ejecta_io PRIVATE OpenMP::OpenMP_CXX)

ejecta_layer(studies)
target_link_libraries(ejecta_studies PUBLIC ejecta_render)

# Figures and reports (src/report/plot.cpp): PLplot with its cairo (PNG) and SVG drivers.
pkg_check_modules(PLPLOT REQUIRED IMPORTED_TARGET plplot-c++)
ejecta_layer(report)
target_link_libraries(ejecta_report PUBLIC ejecta_studies PRIVATE PkgConfig::PLPLOT)

add_library(ejecta INTERFACE)
target_link_libraries(ejecta INTERFACE ejecta_report)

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

# The emergence study: colliding curtain patches where nothing is put in (tools/emergence_study.cpp,
# docs/paper.md "Does mutual collision make the pattern?").
add_executable(emergence_study tools/emergence_study.cpp)
set_target_properties(emergence_study PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(emergence_study PRIVATE ejecta)

if(EJECTA_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB EJECTA_TEST_SOURCES CONFIGURE_DEPENDS tests/*_test.cpp)
  foreach(src ${EJECTA_TEST_SOURCES})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    # ${OpenCV_LIBS}: frames_test writes its videos with videoio; png_file_test writes PNGs of
    # every filter with libpng.
    target_link_libraries(${name} PRIVATE ejecta GTest::gtest GTest::gtest_main ${OpenCV_LIBS}
                          PNG::PNG ZLIB::ZLIB)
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
  # The layering holds when compiling: a source built against ejecta_dem alone finds the core
  # layer's headers and not the analysis' (the layers' include folders, above).
  foreach(probe dem_includes_core dem_includes_analysis)
    add_library(layering_${probe} OBJECT EXCLUDE_FROM_ALL tests/layering/${probe}.cpp)
    target_link_libraries(layering_${probe} PRIVATE ejecta_dem)
    add_test(NAME layering_${probe}
      COMMAND ${CMAKE_COMMAND} --build ${CMAKE_BINARY_DIR} --target layering_${probe})
  endforeach()
  set_tests_properties(layering_dem_includes_analysis PROPERTIES
    PASS_REGULAR_EXPRESSION "ejecta/analysis/analysis.hpp: No such file")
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

# The Python module (python/, docs/python.md). AUTO (the default): built where pybind11 and
# Debian's /usr/bin/python3 with its headers are found, decided again at each configure.
set(EJECTA_BUILD_PYTHON AUTO CACHE STRING "Build the Python module ejecta: ON, OFF or AUTO")
if(EJECTA_BUILD_PYTHON)  # AUTO or ON
  if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python 3 COMPONENTS Interpreter Development.Module QUIET)
  find_package(pybind11 CONFIG QUIET)
  if(Python_FOUND AND pybind11_FOUND)
    add_subdirectory(python)
  elseif(NOT EJECTA_BUILD_PYTHON STREQUAL "AUTO")  # ON: required
    message(FATAL_ERROR "EJECTA_BUILD_PYTHON=ON needs pybind11 (pybind11-dev) and Python 3 (python3-dev)")
  endif()
endif()

if(EJECTA_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB EJECTA_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
  # The decode floor (bench/process_floor.sh) links only OpenCV's core and imgcodecs: it is the
  # process a whole-process analysis is compared with.
  list(REMOVE_ITEM EJECTA_BENCH_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/bench/decode_floor.cpp)
  add_executable(decode_floor bench/decode_floor.cpp)
  target_link_libraries(decode_floor PRIVATE opencv_core opencv_imgcodecs)
  set_target_properties(decode_floor PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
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
