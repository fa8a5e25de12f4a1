# Benchmarks are scripts (see bench/*.sh and docs/BENCHMARKS.md) and small helpers.
add_executable(vv_read_bricks read_bricks.c)
target_link_libraries(vv_read_bricks PRIVATE volvault_core)
add_executable(vv_plot_parc plot_parc.c)
target_link_libraries(vv_plot_parc PRIVATE volvault_core)
add_executable(vv_psnr psnr.c)
target_link_libraries(vv_psnr PRIVATE volvault_core)
