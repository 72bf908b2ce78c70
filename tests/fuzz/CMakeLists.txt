# libFuzzer targets (configure a separate build folder with clang):
#   CXX=clang++-14 cmake -S . -B build-fuzz -DPIRL_FUZZ=ON && cmake --build build-fuzz
# or simply .ci/fuzz [seconds]. The targets compile the few sources they need
# with -fsanitize=fuzzer,address,undefined; LibTorch headers are included but
# nothing of LibTorch is linked.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "PIRL_FUZZ=ON needs clang (libFuzzer): CXX=clang++-14 cmake -S . -B build-fuzz -DPIRL_FUZZ=ON")
endif()

set(pirl_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g -O1)
set(pirl_fuzz_sources
    ${CMAKE_SOURCE_DIR}/src/core/error.cpp
    ${CMAKE_SOURCE_DIR}/src/core/atomic_file.cpp
    ${CMAKE_SOURCE_DIR}/src/io/json_reader.cpp
    ${CMAKE_SOURCE_DIR}/src/io/config.cpp
    ${CMAKE_SOURCE_DIR}/src/io/config_sections.cpp
    ${CMAKE_SOURCE_DIR}/src/io/config_control.cpp
    ${CMAKE_SOURCE_DIR}/src/io/config_autoencoder.cpp
    ${CMAKE_SOURCE_DIR}/src/io/config_system.cpp
    ${CMAKE_SOURCE_DIR}/src/io/dataset_csv.cpp
    ${CMAKE_SOURCE_DIR}/src/io/variants.cpp
    ${CMAKE_SOURCE_DIR}/src/reduction/reduced_model.cpp)
add_library(pirl_fuzz_lib STATIC ${pirl_fuzz_sources})
target_include_directories(pirl_fuzz_lib PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR} ${CMAKE_SOURCE_DIR}/tests
                           ${TORCH_INCLUDE_DIRS})
target_compile_definitions(pirl_fuzz_lib PUBLIC PIRL_VERSION="${PROJECT_VERSION}" JSON_DISABLE_ENUM_SERIALIZATION=1)
target_compile_options(pirl_fuzz_lib PUBLIC -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                       -fno-omit-frame-pointer -g -O1 ${pirl_torch_cxx_flags})
target_link_libraries(pirl_fuzz_lib PUBLIC Eigen3::Eigen nlohmann_json::nlohmann_json)

set(pirl_fuzz_seconds 20 CACHE STRING "Seconds of each labelled fuzz test (ctest -L fuzz)")
foreach(t config dataset_csv)
  add_executable(fuzz_${t} fuzz_${t}.cpp)
  target_link_libraries(fuzz_${t} PRIVATE pirl_fuzz_lib)
  target_compile_options(fuzz_${t} PRIVATE ${pirl_fuzz_flags})
  target_link_options(fuzz_${t} PRIVATE -fsanitize=fuzzer,address,undefined)
  file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/corpus/${t})
endforeach()
# A short pass over the seed corpus and beyond; new inputs go to corpus/<t>.
add_test(NAME fuzz_config_short
         COMMAND fuzz_config -max_total_time=${pirl_fuzz_seconds} -print_final_stats=1 -timeout=10 -rss_limit_mb=2048
                 ${CMAKE_BINARY_DIR}/corpus/config ${CMAKE_SOURCE_DIR}/experiments ${CMAKE_SOURCE_DIR}/tests/data/bad_configs
                 ${CMAKE_SOURCE_DIR}/tests/fuzz/seeds/config)
add_test(NAME fuzz_dataset_csv_short
         COMMAND fuzz_dataset_csv -max_total_time=${pirl_fuzz_seconds} -print_final_stats=1 -timeout=10 -rss_limit_mb=2048
                 ${CMAKE_BINARY_DIR}/corpus/dataset_csv ${CMAKE_SOURCE_DIR}/tests/data/bad_datasets
                 ${CMAKE_SOURCE_DIR}/tests/fuzz/seeds/dataset)
set_tests_properties(fuzz_config_short fuzz_dataset_csv_short PROPERTIES LABELS fuzz)
