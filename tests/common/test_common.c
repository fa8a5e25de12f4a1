/* common/: CRC32C, Morton codes, byte order, parsing, error records. */
#include "../vv_test.h"
#include "vv_common.h"

static void crc32c_vectors(void)
{
    /* Published CRC32C check values (RFC 3720, appendix B.4). */
    CHECK_EQ(vv_crc32c(0, "123456789", 9), 0xE3069283u);
    uint8_t zeros[32] = {0}, ones[32], inc[32];
    memset(ones, 0xff, sizeof ones);
    for (int i = 0; i < 32; i++)
        inc[i] = (uint8_t)i;
    CHECK_EQ(vv_crc32c(0, zeros, 32), 0x8A9136AAu);
    CHECK_EQ(vv_crc32c(0, ones, 32), 0x62A8AB43u);
    CHECK_EQ(vv_crc32c(0, inc, 32), 0x46DD794Eu);
    /* Chaining equals one pass, for every split point and odd lengths. */
    uint8_t buf[1000];
    uint64_t s = 1;
    for (size_t i = 0; i < sizeof buf; i++)
        buf[i] = (uint8_t)vv_test_rand(&s);
    uint32_t whole = vv_crc32c(0, buf, sizeof buf);
    for (size_t cut = 0; cut <= sizeof buf; cut += 37)
        CHECK_EQ(vv_crc32c(vv_crc32c(0, buf, cut), buf + cut, sizeof buf - cut), whole);
    /* A bit-at-a-time reference. */
    uint32_t c = 0xffffffffu;
    for (size_t i = 0; i < sizeof buf; i++) {
        c ^= buf[i];
        for (int k = 0; k < 8; k++)
            c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    }
    CHECK_EQ(~c, whole);
}

static void morton_roundtrip(void)
{
    uint64_t s = 7;
    for (int i = 0; i < 10000; i++) {
        uint32_t x = vv_test_rand(&s) & 0xffff, y = vv_test_rand(&s) & 0xffff,
                 z = vv_test_rand(&s) & 0xffff, a, b, c;
        vv_morton3_decode(vv_morton3(x, y, z), &a, &b, &c);
        CHECK(a == x && b == y && c == z);
    }
    CHECK_EQ(vv_morton3(1, 0, 0), 1);
    CHECK_EQ(vv_morton3(0, 1, 0), 2);
    CHECK_EQ(vv_morton3(0, 0, 1), 4);
    CHECK_EQ(vv_morton3(3, 3, 3), 63);
    CHECK_EQ(vv_morton3(0xffff, 0xffff, 0xffff), 0xffffffffffffULL);
}

static void byte_order(void)
{
    uint8_t b[8];
    vv_be64_put(b, 0x0102030405060708ULL);
    for (int i = 0; i < 8; i++)
        CHECK_EQ(b[i], i + 1);
    CHECK_EQ(vv_be64_get(b), 0x0102030405060708ULL);
    CHECK_EQ(vv_be32_get(b + 4), 0x05060708u);
}

static void parsing(void)
{
    uint64_t v;
    CHECK(vv_parse_size("512M", &v) == VV_OK && v == 512ull << 20);
    CHECK(vv_parse_size("1G", &v) == VV_OK && v == 1ull << 30);
    CHECK(vv_parse_size("1.5GiB", &v) == VV_OK && v == 3ull << 29);
    CHECK(vv_parse_size("64k", &v) == VV_OK && v == 65536);
    CHECK(vv_parse_size("100", &v) == VV_OK && v == 100);
    CHECK(vv_parse_size("", &v) == VV_EINVAL);
    CHECK(vv_parse_size("12Q", &v) == VV_EINVAL);
    CHECK(vv_parse_size("-5M", &v) == VV_EINVAL);
    uint64_t d[3];
    CHECK(vv_parse_u64s("301,370,316", d, 3) == VV_OK && d[0] == 301 && d[2] == 316);
    CHECK(vv_parse_u64s("1x2x3", d, 3) == VV_OK && d[1] == 2);
    CHECK(vv_parse_u64s("1,2", d, 3) == VV_EINVAL);
    CHECK(vv_parse_u64s("1,2,3,4", d, 3) == VV_EINVAL);
    CHECK(vv_parse_u64s("-1,2,3", d, 3) == VV_EINVAL);
    double f[3];
    CHECK(vv_parse_doubles("0.5,0.5,1.25", f, 3) == VV_OK && f[2] == 1.25);
    CHECK(vv_parse_doubles("nan,1,1", f, 3) == VV_EINVAL);
    CHECK(vv_type_parse("u16") == VV_TYPE_U16 && vv_type_size(VV_TYPE_F64) == 8);
    CHECK(vv_type_parse("q7") == VV_TYPE_UNKNOWN);
}

static void error_records(void)
{
    vv_error e = {0};
    CHECK_EQ(vv_error_set(&e, VV_ECORRUPT, 5, "brick %d", 3), VV_ECORRUPT);
    vv_error_set(&e, VV_EIO, 0, "second");
    CHECK_EQ(e.code, VV_ECORRUPT); /* the first failure sticks */
    CHECK(strcmp(e.msg, "brick 3") == 0);
    vv_error_prefix(&e, "store %s", "a.vv");
    CHECK(strcmp(e.msg, "store a.vv: brick 3") == 0);
    CHECK(strcmp(vv_errname(VV_ECORRUPT), "VV_ECORRUPT") == 0);
    CHECK(strcmp(vv_strerror(VV_EBUDGET), "memory budget too small") == 0);
    CHECK(strcmp(vv_errname(-999), "VV_UNKNOWN") == 0);
    char big[2000];
    memset(big, 'x', sizeof big - 1);
    big[sizeof big - 1] = '\0';
    vv_error_prefix(&e, "%s", big); /* truncates, never overflows */
    CHECK(strlen(e.msg) < sizeof e.msg);
    CHECK(strstr(e.msg, ": store a.vv: brick 3") != NULL);
    vv_error_clear(&e);
    CHECK_EQ(e.code, VV_OK);
}

/* Progress reaches the program's drawer, and nothing is drawn without one. */
static int draws, ends;
static uint64_t last_done;

static void count_draw(vv_progress *p, int end)
{
    if (end) {
        ends++;
    } else {
        draws++;
        last_done = p->done;
    }
}

static void progress_drawer(void)
{
    vv_progress p;
    vv_progress_begin(&p, "work", 100);
    vv_progress_update(&p, 10);
    vv_progress_end(&p);
    CHECK_EQ(p.done, 10);
    CHECK_EQ(draws + ends, 0);
    vv_progress_set_drawer(count_draw);
    vv_progress_begin(&p, "work", 100);
    CHECK(p.t_start > 0 && p.total == 100 && p.done == 0 && !p.shown);
    vv_progress_update(&p, 40);
    vv_progress_update(&p, 100);
    vv_progress_end(&p);
    CHECK_EQ(draws, 2);
    CHECK_EQ(ends, 1);
    CHECK_EQ(last_done, 100);
    vv_progress_set_drawer(NULL);
    vv_progress_update(&p, 50);
    CHECK_EQ(draws, 2);
}

int main(int argc, char **argv)
{
    static const vv_test_case cases[] = {
        {"crc32c", crc32c_vectors}, {"morton", morton_roundtrip}, {"byte_order", byte_order},
        {"parsing", parsing},       {"errors", error_records},     {"progress", progress_drawer},
    };
    return vv_test_main(argc, argv, cases, sizeof cases / sizeof cases[0]);
}
