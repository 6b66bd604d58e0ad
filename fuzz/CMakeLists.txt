# Fuzz build of dh_vlm's readers (issue #15): a standalone CMake project, separate from the catkin
# build and from CI, driven by scripts/fuzz.sh (cmake -S fuzz -B build-fuzz). clang + libFuzzer
# with AddressSanitizer and UndefinedBehaviorSanitizer. The core sources are compiled here again
# with the sanitizers (static libraries, no ROS, no libtorch: the safetensors target parses the
# header through src/core/nn/safetensors_header.cpp only). fuzz/PREFIX_NAME_fuzz.cpp ->
# PREFIX_NAME_fuzz, linked to the library of its prefix (data, text, nn).
cmake_minimum_required(VERSION 3.16)
# C as well: PCL pulls in VTK, whose MPI dependency is looked up as a C target.
project(dh_vlm_fuzz C CXX)

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz build needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

get_filename_component(DH_VLM_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/.. ABSOLUTE)
# UBSan findings abort (no recovery) so that libFuzzer records them as crashes.
set(DH_VLM_SANITIZE -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
add_compile_options(${DH_VLM_SANITIZE} -fsanitize=fuzzer-no-link -g)
add_link_options(${DH_VLM_SANITIZE})

find_package(PCL REQUIRED COMPONENTS common io)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(nlohmann_json REQUIRED)
find_package(Eigen3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(PCRE2 REQUIRED libpcre2-8)
pkg_check_modules(ICU REQUIRED icu-uc)

function(dh_vlm_fuzz_library name)
  add_library(dh_vlm_fuzz_${name} STATIC ${ARGN})
  target_include_directories(dh_vlm_fuzz_${name} PUBLIC ${DH_VLM_ROOT}/include)
endfunction()

file(GLOB DH_VLM_COMMON_SOURCES CONFIGURE_DEPENDS ${DH_VLM_ROOT}/src/core/common/*.cpp)
dh_vlm_fuzz_library(common ${DH_VLM_COMMON_SOURCES})

file(GLOB DH_VLM_DATA_SOURCES CONFIGURE_DEPENDS ${DH_VLM_ROOT}/src/core/data/*.cpp)
dh_vlm_fuzz_library(data ${DH_VLM_DATA_SOURCES})
target_include_directories(dh_vlm_fuzz_data SYSTEM PUBLIC ${PCL_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS}
                                                         ${EIGEN3_INCLUDE_DIR})
target_compile_definitions(dh_vlm_fuzz_data PUBLIC ${PCL_DEFINITIONS})
target_link_libraries(dh_vlm_fuzz_data PUBLIC dh_vlm_fuzz_common ${PCL_LIBRARIES} ${OpenCV_LIBS}
                                              nlohmann_json::nlohmann_json)

file(GLOB DH_VLM_TEXT_SOURCES CONFIGURE_DEPENDS ${DH_VLM_ROOT}/src/core/text/*.cpp)
dh_vlm_fuzz_library(text ${DH_VLM_TEXT_SOURCES})
target_include_directories(dh_vlm_fuzz_text SYSTEM PRIVATE ${PCRE2_INCLUDE_DIRS} ${ICU_INCLUDE_DIRS})
target_link_libraries(dh_vlm_fuzz_text PUBLIC dh_vlm_fuzz_common nlohmann_json::nlohmann_json
                                       PRIVATE ${PCRE2_LIBRARIES} ${ICU_LIBRARIES})

dh_vlm_fuzz_library(nn ${DH_VLM_ROOT}/src/core/nn/safetensors_header.cpp)
target_link_libraries(dh_vlm_fuzz_nn PUBLIC dh_vlm_fuzz_common nlohmann_json::nlohmann_json)

file(GLOB DH_VLM_FUZZ_TARGETS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cpp)
foreach(src ${DH_VLM_FUZZ_TARGETS})
  get_filename_component(name ${src} NAME_WE)
  string(REGEX MATCH "^[a-z]+" lib ${name})
  add_executable(${name} ${src})
  target_compile_definitions(${name} PRIVATE DH_VLM_TEST_DATA_DIR="${DH_VLM_ROOT}/test/data")
  target_link_libraries(${name} dh_vlm_fuzz_${lib})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endforeach()
