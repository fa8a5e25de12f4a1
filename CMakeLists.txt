cmake_minimum_required(VERSION 3.25)
project(VolVault VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(VV_WERROR "Treat warnings as errors" ON)
option(VV_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(VV_TSAN "Build with ThreadSanitizer" OFF)
option(VV_FUZZ "Build the fuzz targets for libFuzzer (clang), everything instrumented" OFF)
# MPI (docs/SCALE.md): on when an MPI is installed (scripts/deps installs Open MPI), except
# in the instrumented builds (MPI's own allocations would read as leaks there).
find_package(MPI COMPONENTS C QUIET)
if(MPI_C_FOUND AND NOT VV_SANITIZE AND NOT VV_TSAN AND NOT VV_FUZZ)
  set(VV_MPI_DEFAULT ON)
else()
  set(VV_MPI_DEFAULT OFF)
endif()
option(VV_MPI "volvault runs under mpirun: sort-last rendering across ranks" ${VV_MPI_DEFAULT})
if(VV_MPI AND NOT MPI_C_FOUND)
  message(FATAL_ERROR "VV_MPI=ON, but no MPI was found (install libopenmpi-dev and openmpi-bin)")
endif()

add_compile_options(-Wall -Wextra -Wshadow $<$<COMPILE_LANGUAGE:C>:-Wstrict-prototypes>)
if(VV_WERROR)
  add_compile_options(-Werror)
endif()
if(VV_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()
if(VV_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
if(VV_SANITIZE)
  # -O1 (after the build type's flags, so it wins over Debug's -O0) as the sanitizers' own
  # documentation advises: the CI's sanitizer stage runs about three times faster, asserts kept.
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all -O1)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(TIFF REQUIRED)

function(vv_find_lib var name header)
  find_library(${var}_LIB NAMES ${name})
  find_path(${var}_INC NAMES ${header})
  if(NOT ${var}_LIB OR NOT ${var}_INC)
    message(FATAL_ERROR "${name} not found (header ${header}); install the Debian package named in README.md")
  endif()
endfunction()
vv_find_lib(BDB "db-5.3;db" db.h)
vv_find_lib(LZO lzo2 lzo/lzo1x.h)
vv_find_lib(LZ4 lz4 lz4.h)
vv_find_lib(ZSTD zstd zstd.h)
vv_find_lib(BLOSC blosc blosc.h)
# DICOM through GDCM (C++), behind the C interface in preprocess/dicom_gdcm.h.
find_package(GDCM REQUIRED)
vv_find_lib(TEEM teem teem/nrrd.h)
vv_find_lib(NIFTI2 nifti2 nifti/nifti2_io.h)
vv_find_lib(ZNZ znz nifti/znzlib.h)
vv_find_lib(JANSSON jansson jansson.h)
# Movies (volvault animate): H.264 in MP4 through Debian's FFmpeg libraries (their headers
# here; the libraries are opened when a movie is written).
vv_find_lib(AVCODEC avcodec libavcodec/avcodec.h)
vv_find_lib(AVFORMAT avformat libavformat/avformat.h)
vv_find_lib(AVUTIL avutil libavutil/avutil.h)
vv_find_lib(SWSCALE swscale libswscale/swscale.h)

find_package(PNG REQUIRED)
find_package(OpenGL REQUIRED COMPONENTS OpenGL EGL)

# The ray caster's GLSL is compiled into the library.
foreach(shader raycast raycast_common)
  if(shader STREQUAL "raycast_common")
    set(src ${CMAKE_SOURCE_DIR}/render/${shader}.glsl)
  else()
    set(src ${CMAKE_SOURCE_DIR}/render/${shader}.comp.glsl)
  endif()
  add_custom_command(
    OUTPUT ${CMAKE_BINARY_DIR}/${shader}_glsl.c
    COMMAND ${CMAKE_COMMAND} -DIN=${src} -DOUT=${CMAKE_BINARY_DIR}/${shader}_glsl.c
            -DNAME=vv__${shader}_glsl -P ${CMAKE_SOURCE_DIR}/cmake/embed.cmake
    DEPENDS ${src} ${CMAKE_SOURCE_DIR}/cmake/embed.cmake
    COMMENT "Embedding ${shader} shader")
endforeach()

add_library(volvault_core STATIC
  common/common_error.c
  common/common_util.c
  store/store_record.c
  store/store_meta.c
  store/store_bdb.c
  store/store_region.c
  store/store_shard.c
  store/store_verify.c
  preprocess/reader.c
  preprocess/reader_nrrd.c
  preprocess/reader_nifti.c
  preprocess/reader_tiff.c
  preprocess/reader_zarr.c
  preprocess/reader_dicom.c
  preprocess/dicom_gdcm.cxx
  preprocess/writer.c
  preprocess/writer_zarr.c
  preprocess/labels.c
  preprocess/pyramid.c
  preprocess/filter.c
  preprocess/gradient.c
  preprocess/ingest.c
  datasets/phantom.c
  analysis/analysis_stats.c
  analysis/analysis_mesh.c
  analysis/analysis_region.c
  render/render_tf.c
  render/render_labels.c
  render/render_slice.c
  render/render_view.c
  render/render_octree.c
  render/render_reference.c
  render/render_loader.c
  render/render_gl.c
  render/render_frame.c
  render/render_parc.c
  render/render_lightfield.c
  render/render_mesh.c
  render/render_trace.c
  render/render_pick.c
  render/render_anim.c
  render/render_world.c
  ${CMAKE_BINARY_DIR}/raycast_glsl.c
  ${CMAKE_BINARY_DIR}/raycast_common_glsl.c
)
target_include_directories(volvault_core PUBLIC common store preprocess datasets analysis render
  PRIVATE ${BDB_INC} ${LZO_INC} ${TEEM_INC} ${JANSSON_INC} ${NIFTI2_INC}/nifti)
target_compile_definitions(volvault_core PRIVATE _FILE_OFFSET_BITS=64 _DEFAULT_SOURCE)
target_link_libraries(volvault_core PUBLIC
  ${BDB_LIB} ${LZO_LIB} ${LZ4_LIB} ${ZSTD_LIB} ${BLOSC_LIB} gdcmMSFF ${TEEM_LIB} ${NIFTI2_LIB} ${ZNZ_LIB} ${JANSSON_LIB}
  TIFF::TIFF ZLIB::ZLIB PNG::PNG OpenGL::OpenGL OpenGL::EGL Threads::Threads m)

vv_find_lib(MHD microhttpd microhttpd.h)
find_package(JPEG REQUIRED)

# The viewer's page, script and style sheet are compiled into the program.
foreach(asset index.html viewer.js viewer.css)
  string(MAKE_C_IDENTIFIER ${asset} asset_id)
  add_custom_command(
    OUTPUT ${CMAKE_BINARY_DIR}/web_${asset_id}.c
    COMMAND ${CMAKE_COMMAND} -DIN=${CMAKE_SOURCE_DIR}/apps/web/${asset}
            -DOUT=${CMAKE_BINARY_DIR}/web_${asset_id}.c -DNAME=vv__web_${asset_id}
            -P ${CMAKE_SOURCE_DIR}/cmake/embed.cmake
    DEPENDS ${CMAKE_SOURCE_DIR}/apps/web/${asset} ${CMAKE_SOURCE_DIR}/cmake/embed.cmake
    COMMENT "Embedding the viewer's ${asset}")
  list(APPEND web_assets ${CMAKE_BINARY_DIR}/web_${asset_id}.c)
endforeach()

# The server's view-state parser, frame encoders and the comparison views it shares with
# render (the fuzz target links them too).
add_library(volvault_serve STATIC apps/serve_state.c apps/serve_encode.c apps/compare.c)
target_include_directories(volvault_serve PUBLIC apps PRIVATE ${JANSSON_INC})
target_link_libraries(volvault_serve PUBLIC volvault_core JPEG::JPEG)

add_executable(volvault apps/volvault.c apps/log.c apps/cmd_ingest.c apps/cmd_store.c apps/cmd_render.c
  apps/cmd_stats.c
  apps/cmd_mesh.c
  apps/cmd_measure.c
  apps/cmd_animate.c
  apps/cmd_slice.c
  apps/cmd_parc.c
  apps/cmd_lightfield.c
  apps/cmd_world.c
  apps/cmd_serve.c
  apps/vv_mpi.c
  ${web_assets})
target_include_directories(volvault PRIVATE ${MHD_INC} ${JANSSON_INC} ${AVCODEC_INC})
# FFmpeg's libraries are opened at run time by `animate` alone (apps/cmd_animate.c).
target_link_libraries(volvault PRIVATE volvault_serve volvault_core ${MHD_LIB} ${CMAKE_DL_LIBS})
if(VV_MPI)
  target_compile_definitions(volvault PRIVATE VV_WITH_MPI)
  target_link_libraries(volvault PRIVATE MPI::MPI_C)
endif()

enable_testing()
add_subdirectory(tests)
add_subdirectory(bench)
