find_package(GTest REQUIRED)
include(GoogleTest)

# Paths the tests need (source tree, the pirl binary), in a generated header
# rather than -D flags so that the precompiled header stays reusable.
file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/gen/test_paths.hpp CONTENT
"#pragma once
#define PIRL_SOURCE_DIR \"${CMAKE_SOURCE_DIR}\"
#define PIRL_BINARY \"$<TARGET_FILE:pirl>\"
#define PIRL_TEST_TMP \"${CMAKE_CURRENT_BINARY_DIR}/tmp\"
")

add_library(pirl_test_support STATIC support/test_support.cpp)
target_link_libraries(pirl_test_support PUBLIC pirl_app GTest::gtest)
target_include_directories(pirl_test_support PUBLIC ${CMAKE_CURRENT_BINARY_DIR}/gen ${CMAKE_CURRENT_SOURCE_DIR})
target_precompile_headers(pirl_test_support REUSE_FROM pirl_pch_torch)

# One binary per concern folder. Files named *_slow_test.cpp go into a second
# binary labelled "slow", which the default suite (ctest -LE slow) skips.
function(pirl_tests DIR)
  file(GLOB fast CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${DIR}/*_test.cpp)
  file(GLOB slow CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${DIR}/*_slow_test.cpp)
  if(slow)
    list(REMOVE_ITEM fast ${slow})
  endif()
  foreach(kind fast slow)
    if(${kind})
      set(t test_${DIR}_${kind})
      add_executable(${t} ${${kind}})
      target_link_libraries(${t} PRIVATE pirl_test_support GTest::gtest_main)
      target_precompile_headers(${t} REUSE_FROM pirl_pch_torch)
      add_dependencies(${t} pirl)
      # One label per binary: gtest_discover_tests' PROPERTIES are key/value
      # pairs, so a list-valued LABELS would be split and lose "slow".
      set(label ${DIR})
      if(kind STREQUAL "slow")
        set(label slow)
      endif()
      gtest_discover_tests(${t} WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
        PROPERTIES LABELS ${label} DISCOVERY_TIMEOUT 120)
    endif()
  endforeach()
endfunction()

foreach(d core systems reduction sampling reference pde training io models control features pipeline app dist)
  pirl_tests(${d})
endforeach()
