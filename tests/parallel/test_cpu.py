from uivnav.evaluate.reproduce import ReproduceConfig
from uivnav.parallel.cpu import native_bf16

AVX2 = "processor\t: 0\nflags\t\t: fpu sse2 avx avx2 fma\n"
SAPPHIRE = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n"


def test_native_bf16_reads_the_cpu_flags():
    assert not native_bf16(AVX2)
    assert native_bf16(SAPPHIRE)
    assert native_bf16("flags : avx512f amx_bf16\n")
    assert not native_bf16("model name : avx512_bf16 in a name, not a flag\n")
    assert not native_bf16("")


def test_reproduce_trains_in_bf16_only_where_the_cpu_has_it():
    assert ReproduceConfig().bf16 == native_bf16()
    assert ReproduceConfig(bf16=True).bf16
