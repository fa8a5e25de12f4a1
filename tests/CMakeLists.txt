# Each case is its own CTest test: NAME suite.case, with labels and a timeout.
function(vv_test_suite suite source)
  cmake_parse_arguments(ARG "" "TIMEOUT;LABELS" "CASES" ${ARGN})
  add_executable(test_${suite} ${source})
  target_link_libraries(test_${suite} PRIVATE volvault_core)
  # Test paths are built from a temporary folder name into fixed buffers on purpose.
  target_compile_options(test_${suite} PRIVATE $<$<C_COMPILER_ID:GNU>:-Wno-format-truncation>)
  target_include_directories(test_${suite} PRIVATE ${CMAKE_SOURCE_DIR}/store ${CMAKE_SOURCE_DIR}/preprocess)
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 120)
  endif()
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  foreach(c ${ARG_CASES})
    add_test(NAME ${suite}.${c} COMMAND test_${suite} ${c})
    set_tests_properties(${suite}.${c} PROPERTIES TIMEOUT ${ARG_TIMEOUT} LABELS "${ARG_LABELS}")
  endforeach()
endfunction()

vv_test_suite(common common/test_common.c
  CASES crc32c morton byte_order parsing errors progress)
vv_test_suite(store store/test_store.c
  CASES record_roundtrip record_predict key_order store_roundtrip level_iteration region_read open_errors sharded)
vv_test_suite(ingest preprocess/test_ingest.c TIMEOUT 300
  CASES readers_raw readers_nrrd readers_nifti readers_nifti_nd readers_mhd readers_tiff
        readers_tiff_formats pyramid_levels label_rule odd_sizes uniform_absent gradients
        refusals filters label_tables real_mricron nibabel_files)
target_include_directories(test_ingest PRIVATE ${NIFTI2_INC}/nifti)

vv_test_suite(stats analysis/test_stats.c TIMEOUT 300
  CASES brute_compare brute_wide refusals real_aal)
target_include_directories(test_stats PRIVATE ${NIFTI2_INC}/nifti)
vv_test_suite(mesh analysis/test_mesh.c CASES table closed sphere)

vv_test_suite(faults reliability/test_faults.c TIMEOUT 300 LABELS "gl"
  CASES flipped_bytes truncated_db)

add_subdirectory(fuzz)

add_executable(vv_cmp_stores cli/cmp_stores.c)
target_link_libraries(vv_cmp_stores PRIVATE volvault_core)
add_executable(vv_dead_writer cli/dead_writer.c)
target_link_libraries(vv_dead_writer PRIVATE volvault_core)
add_executable(vv_mkbad cli/mkbad.c)
target_link_libraries(vv_mkbad PRIVATE ZLIB::ZLIB TIFF::TIFF)
add_test(NAME cli.bad_input COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/bad_input.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_mkbad>)
set_tests_properties(cli.bad_input PROPERTIES TIMEOUT 120 LABELS unit)
add_test(NAME cli.roundtrip COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/roundtrip.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.roundtrip PROPERTIES TIMEOUT 300 LABELS unit)

vv_test_suite(render render/test_render.c TIMEOUT 600 LABELS "gl"
  CASES tf_files ropes_unbalanced psnr_phantom psnr_mricron tf_culling progressive box_rect
        upload_failure cut_slots)
target_include_directories(test_render PRIVATE ${CMAKE_SOURCE_DIR}/render)
vv_test_suite(labels render/test_labels.c TIMEOUT 600 LABELS "gl"
  CASES lut_spec lut_wide psnr_wide_labels slice_aniso slice_hippocampus psnr_label_modes nearest_exact compare_self
        compose_views)
vv_test_suite(parc render/test_parc.c TIMEOUT 600 LABELS "gl"
  CASES parc_levels)
target_include_directories(test_parc PRIVATE ${CMAKE_SOURCE_DIR}/render)
vv_test_suite(world render/test_world.c TIMEOUT 600 LABELS "gl"
  CASES side_by_side rotated overlap_priority plane_cut sixteen csg shell parc_world occlusion
        features label_channels placed_oblique meshes)
target_include_directories(test_world PRIVATE ${CMAKE_SOURCE_DIR}/render)
vv_test_suite(anim render/test_anim.c CASES interpolation refusals)
vv_test_suite(trace render/test_trace.c TIMEOUT 600 LABELS "gl"
  CASES shadow_shape mirror lights_add out_of_core refusals pick many_volumes)
target_include_directories(test_trace PRIVATE ${CMAKE_SOURCE_DIR}/render)
vv_test_suite(one render/test_one.c TIMEOUT 600 LABELS "gl"
  CASES world_of_one)
target_compile_definitions(test_one PRIVATE VV_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
vv_test_suite(lightfield render/test_lightfield.c TIMEOUT 600 LABELS "gl"
  CASES observer packing_partial display_errors quilt_views)
target_include_directories(test_lightfield PRIVATE ${CMAKE_SOURCE_DIR}/render)
target_compile_definitions(test_lightfield PRIVATE VV_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_include_directories(test_labels PRIVATE ${CMAKE_SOURCE_DIR}/render ${NIFTI2_INC}/nifti)
add_test(NAME cli.parc COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/parc.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.parc PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.lightfield COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/lightfield.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.lightfield PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.world COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/world.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.world PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.world_coords COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/world_coords.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.world_coords PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.selfcontained COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/selfcontained.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.selfcontained PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.zarr COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/zarr.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.zarr PROPERTIES TIMEOUT 300 LABELS unit)
add_test(NAME cli.dicom COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/dicom.sh $<TARGET_FILE:volvault>)
add_test(NAME cli.mesh COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/mesh.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.mesh PROPERTIES TIMEOUT 300 LABELS unit)
add_test(NAME cli.animate COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/animate.sh $<TARGET_FILE:volvault>)
# Sort-last rendering under mpirun (built with VV_MPI: Open MPI installed).
if(VV_MPI)
  add_test(NAME cli.mpi COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/mpi.sh $<TARGET_FILE:volvault>)
  set_tests_properties(cli.mpi PROPERTIES TIMEOUT 900 LABELS "gl")
  add_test(NAME cli.mpi_ingest COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/mpi_ingest.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_cmp_stores>)
  set_tests_properties(cli.mpi_ingest PROPERTIES TIMEOUT 900)
endif()
set_tests_properties(cli.animate PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.labels32 COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/labels32.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.labels32 PROPERTIES TIMEOUT 300 LABELS "gl")
set_tests_properties(cli.dicom PROPERTIES TIMEOUT 300 LABELS unit)
add_test(NAME cli.format1 COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/format1.sh $<TARGET_FILE:volvault>
  $<TARGET_FILE:vv_psnr> ${CMAKE_CURRENT_SOURCE_DIR}/store/fixtures/format1.tar.xz)
set_tests_properties(cli.format1 PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.concurrent COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/concurrent.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.concurrent PROPERTIES TIMEOUT 300 LABELS "gl")
add_test(NAME cli.diskfull COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/diskfull.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_cmp_stores>)
set_tests_properties(cli.diskfull PROPERTIES TIMEOUT 300 LABELS unit SKIP_RETURN_CODE 77)
add_test(NAME cli.readonly COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/readonly.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.readonly PROPERTIES TIMEOUT 300 LABELS "gl" SKIP_RETURN_CODE 77)
add_test(NAME cli.verify_copy COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/verify_copy.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_dead_writer>)
set_tests_properties(cli.verify_copy PROPERTIES TIMEOUT 120 LABELS unit)
add_test(NAME cli.columns COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/columns.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_cmp_stores>)
set_tests_properties(cli.columns PROPERTIES TIMEOUT 900)
if(VV_SANITIZE)
    # AddressSanitizer's shadow memory and quarantine count in the peak RSS.
    set_tests_properties(cli.columns PROPERTIES ENVIRONMENT "VV_SANITIZED=1")
endif()
add_test(NAME cli.resume COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/resume.sh $<TARGET_FILE:volvault> $<TARGET_FILE:vv_cmp_stores>)
set_tests_properties(cli.resume PROPERTIES TIMEOUT 900 LABELS "slow")
add_test(NAME cli.bounded_memory COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/bounded_memory.sh $<TARGET_FILE:volvault>)
set_tests_properties(cli.bounded_memory PROPERTIES TIMEOUT 900 LABELS "slow;gl")

# volvault serve: its HTTP API (server.mjs) and its page in Debian's chromium (viewer.mjs),
# both in Node.js; scripts/deps installs Node.js, chromium and playwright-core.
find_program(VV_NODE node)
foreach(t server viewer)
  if(VV_NODE)
    add_test(NAME serve.${t} COMMAND ${VV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/${t}.mjs
             $<TARGET_FILE:volvault> WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/browser)
  else()
    add_test(NAME serve.${t} COMMAND sh -c "echo 'node not found: run scripts/deps'; exit 1")
  endif()
  set_tests_properties(serve.${t} PROPERTIES TIMEOUT 600 LABELS "gl;browser")
endforeach()
# serve under mpirun: rank 0 serves, every rank draws (docs/SCALE.md).
if(VV_MPI AND VV_NODE)
  add_test(NAME serve.mpi COMMAND ${VV_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/browser/mpi_serve.mjs
           $<TARGET_FILE:volvault> WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/browser)
  set_tests_properties(serve.mpi PROPERTIES TIMEOUT 600 LABELS "gl")
endif()
