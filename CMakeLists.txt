cmake_minimum_required(VERSION 3.18)
project(pirl VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(PIRL_BUILD_TESTS "Build the GoogleTest suite" ON)
option(PIRL_FUZZ "Build only the libFuzzer targets (clang; use a separate build folder, see .ci/fuzz)" OFF)

find_package(Torch REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(cxxopts REQUIRED)
find_package(Threads REQUIRED)

separate_arguments(pirl_torch_cxx_flags UNIX_COMMAND "${TORCH_CXX_FLAGS}")
if(PIRL_FUZZ)
  enable_testing()
  add_subdirectory(tests/fuzz)
  return()
endif()

# Flags shared by every pirl target. Precompiled headers are reused across
# targets, which requires identical flags, so everything goes through here.
add_library(pirl_flags INTERFACE)
target_include_directories(pirl_flags INTERFACE ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR})
# Choice enums reach JSON by their names (core/enum_names.hpp), never as
# integers: nlohmann's implicit enum conversion is switched off.
target_compile_definitions(pirl_flags INTERFACE PIRL_VERSION="${PROJECT_VERSION}" JSON_DISABLE_ENUM_SERIALIZATION=1)
target_compile_options(pirl_flags INTERFACE -Wall -Wextra -Wno-unused-parameter)
# LibTorch's ABI define reaches every target through the libraries' link
# interface; give it to all targets so the light PCH stays valid too.
target_compile_options(pirl_flags INTERFACE ${pirl_torch_cxx_flags})
target_link_libraries(pirl_flags INTERFACE Eigen3::Eigen nlohmann_json::nlohmann_json Threads::Threads)

# Two precompiled headers: a heavy one with LibTorch for the few libraries that
# run autograd or TorchScript, and a light one (Eigen, JSON, std) for the rest.
add_library(pirl_pch_torch STATIC cmake/pch_torch.cpp)
target_link_libraries(pirl_pch_torch PUBLIC pirl_flags ${TORCH_LIBRARIES})
target_precompile_headers(pirl_pch_torch PRIVATE cmake/pch_torch.hpp)

add_library(pirl_pch_light STATIC cmake/pch_light.cpp)
target_link_libraries(pirl_pch_light PUBLIC pirl_flags)
target_precompile_headers(pirl_pch_light PRIVATE cmake/pch_light.hpp)

# pirl_library(NAME <lib> DIR <dir> [TORCH] DEPS ...): one small library per
# src/ concern; sources are the .cpp files in its folder.
function(pirl_library)
  cmake_parse_arguments(P "TORCH" "NAME;DIR" "DEPS" ${ARGN})
  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/${P_DIR}/*.cpp)
  if(NOT srcs)  # a concern whose sources have not landed yet
    set(srcs ${CMAKE_SOURCE_DIR}/cmake/pch_light.cpp)
  endif()
  add_library(${P_NAME} STATIC ${srcs})
  target_link_libraries(${P_NAME} PUBLIC pirl_flags ${P_DEPS})
  if(P_TORCH)
    target_link_libraries(${P_NAME} PUBLIC ${TORCH_LIBRARIES})
    target_precompile_headers(${P_NAME} REUSE_FROM pirl_pch_torch)
  else()
    target_precompile_headers(${P_NAME} REUSE_FROM pirl_pch_light)
  endif()
endfunction()

pirl_library(NAME pirl_core      DIR src/core)
# The process group (c10d Gloo) and the local launcher. Light PCH: only
# process_group.cpp includes the c10d headers; the algorithms see the
# Communicator interface (core/communicator.hpp) through RunContext.
pirl_library(NAME pirl_parallel  DIR src/parallel  DEPS pirl_core)
target_link_libraries(pirl_parallel PUBLIC ${TORCH_LIBRARIES})
pirl_library(NAME pirl_systems   DIR src/systems   TORCH DEPS pirl_core)
pirl_library(NAME pirl_reduction DIR src/reduction TORCH DEPS pirl_systems)
pirl_library(NAME pirl_sampling  DIR src/sampling  DEPS pirl_reduction)
pirl_library(NAME pirl_reference DIR src/reference DEPS pirl_reduction)
pirl_library(NAME pirl_models    DIR models        TORCH DEPS pirl_core)
pirl_library(NAME pirl_pde       DIR src/pde       TORCH DEPS pirl_reduction pirl_models)
pirl_library(NAME pirl_training  DIR src/training  TORCH DEPS pirl_pde pirl_sampling pirl_reference)
pirl_library(NAME pirl_control   DIR src/control   TORCH DEPS pirl_sampling pirl_reference pirl_models)
pirl_library(NAME pirl_features  DIR src/features  TORCH DEPS pirl_reduction pirl_models)
pirl_library(NAME pirl_io        DIR src/io        TORCH DEPS pirl_training pirl_control pirl_features)
pirl_library(NAME pirl_pipeline  DIR src/pipeline  TORCH DEPS pirl_io)

# The CLI is a library (run_cli) plus a one-line main, so that tests can run
# the binary's code path in-process.
file(GLOB app_srcs CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/app/*.cpp)
list(REMOVE_ITEM app_srcs ${CMAKE_SOURCE_DIR}/src/app/main.cpp)
add_library(pirl_app STATIC ${app_srcs})
target_link_libraries(pirl_app PUBLIC pirl_pipeline pirl_parallel cxxopts::cxxopts)
target_precompile_headers(pirl_app REUSE_FROM pirl_pch_torch)
add_executable(pirl ${CMAKE_SOURCE_DIR}/src/app/main.cpp)
target_link_libraries(pirl PRIVATE pirl_app)
target_precompile_headers(pirl REUSE_FROM pirl_pch_torch)

if(PIRL_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
