# Run in an empty folder: Taichi writes the kernel's optimised LLVM IR there (taichi_kernel_cpu_llvm_ir_optimized_0000.ll).
# Its fmul / fadd carry "reassoc ninf nsz" but not "contract": LLVM may not fuse them (ir_kernel_fp_ops.txt).
import taichi as ti
ti.init(arch=ti.cpu, print_kernel_llvm_ir_optimized=True, offline_cache=False, fast_math=True)
a=ti.Vector.field(3, ti.f32, shape=1024); b=ti.Vector.field(3, ti.f32, shape=1024)
@ti.kernel
def k(s: ti.f32):
    for i in a:
        a[i] = a[i]*s + b[i]*b[i]
k(2.0)
