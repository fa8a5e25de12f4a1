// The C interface to GDCM declared in dicom_gdcm.h. Every call catches what GDCM throws
// (guarded) and keeps GDCM from printing.
#include "dicom_gdcm.h"

#include <gdcmAttribute.h>
#include <gdcmImageHelper.h>
#include <gdcmImageReader.h>
#include <gdcmReader.h>
#include <gdcmStringFilter.h>
#include <gdcmTrace.h>

#include <cstdio>
#include <cstring>
#include <set>
#include <string>

namespace {

/* GDCM's warnings and errors would go to stderr: the library never prints. */
void quiet()
{
    gdcm::Trace::WarningOff();
    gdcm::Trace::ErrorOff();
    gdcm::Trace::DebugOff();
}

void say(char *msg, size_t cap, const char *text)
{
    if (msg && cap)
        std::snprintf(msg, cap, "%s", text);
}

std::string value(const gdcm::File &f, gdcm::Tag t)
{
    gdcm::StringFilter sf;
    sf.SetFile(f);
    if (!f.GetDataSet().FindDataElement(t))
        return "";
    std::string s = sf.ToString(t);
    while (!s.empty() && (s.back() == ' ' || s.back() == '\0'))
        s.pop_back();
    return s;
}

/* Runs f with GDCM quiet; what it throws becomes msg and -1. */
template <typename F> int guarded(char *msg, size_t cap, const char *what, F f)
{
    try {
        quiet();
        return f();
    } catch (const std::exception &e) {
        say(msg, cap, e.what());
    } catch (...) {
        say(msg, cap, what);
    }
    return -1;
}

/* Reads path's header, up to its pixel data. */
bool read_header(gdcm::Reader &r, const char *path)
{
    r.SetFileName(path);
    std::set<gdcm::Tag> skip;
    return r.ReadUpToTag(gdcm::Tag(0x7fe0, 0x0010), skip);
}

void copy(char *dst, size_t cap, const std::string &s)
{
    std::snprintf(dst, cap, "%s", s.c_str());
}

int parse_doubles(const std::string &s, double *out, int n)
{
    int got = 0;
    const char *p = s.c_str();
    while (got < n && *p) {
        char *end;
        double v = std::strtod(p, &end);
        if (end == p)
            break;
        out[got++] = v;
        p = end;
        while (*p == '\\' || *p == ' ')
            p++;
    }
    return got;
}

} // namespace

extern "C" int vv__dcm_read_header(const char *path, vv__dcm_header *h, char *msg, size_t cap)
{
    return guarded(msg, cap, "the DICOM library failed to read it", [&]() -> int {
        std::memset(h, 0, sizeof *h);
        gdcm::Reader r;
        if (!read_header(r, path)) {
            say(msg, cap, "not a DICOM file");
            return -1;
        }
        const gdcm::File &f = r.GetFile();
        copy(h->series_uid, sizeof h->series_uid, value(f, gdcm::Tag(0x0020, 0x000e)));
        copy(h->series_desc, sizeof h->series_desc, value(f, gdcm::Tag(0x0008, 0x103e)));
        copy(h->modality, sizeof h->modality, value(f, gdcm::Tag(0x0008, 0x0060)));
        copy(h->photometric, sizeof h->photometric, value(f, gdcm::Tag(0x0028, 0x0004)));
        copy(h->transfer_syntax, sizeof h->transfer_syntax,
             value(f, gdcm::Tag(0x0002, 0x0010)));
        std::string rows = value(f, gdcm::Tag(0x0028, 0x0010)),
                    cols = value(f, gdcm::Tag(0x0028, 0x0011));
        if (rows.empty() || cols.empty()) {
            say(msg, cap, "a DICOM file without an image (no Rows or Columns)");
            return -1;
        }
        h->rows = std::atoi(rows.c_str());
        h->cols = std::atoi(cols.c_str());
        std::string nf = value(f, gdcm::Tag(0x0028, 0x0008));
        h->frames = nf.empty() ? 1 : std::atoi(nf.c_str());
        h->bits_allocated = std::atoi(value(f, gdcm::Tag(0x0028, 0x0100)).c_str());
        h->bits_stored = std::atoi(value(f, gdcm::Tag(0x0028, 0x0101)).c_str());
        h->pixel_representation = std::atoi(value(f, gdcm::Tag(0x0028, 0x0103)).c_str());
        std::string spp = value(f, gdcm::Tag(0x0028, 0x0002));
        h->samples = spp.empty() ? 1 : std::atoi(spp.c_str());
        /* Geometry: single frames from their own tags; GDCM's helper knows where enhanced
         * multi-frame objects keep it (the functional groups). */
        if (h->frames <= 1) {
            h->have_position = parse_doubles(value(f, gdcm::Tag(0x0020, 0x0032)), h->position, 3) == 3;
            h->have_orientation =
                parse_doubles(value(f, gdcm::Tag(0x0020, 0x0037)), h->orientation, 6) == 6;
            h->pixel_spacing[0] = h->pixel_spacing[1] = 1;
            parse_doubles(value(f, gdcm::Tag(0x0028, 0x0030)), h->pixel_spacing, 2);
            std::string s = value(f, gdcm::Tag(0x0028, 0x1053)), i = value(f, gdcm::Tag(0x0028, 0x1052));
            h->slope = s.empty() ? 1 : std::strtod(s.c_str(), nullptr);
            h->intercept = i.empty() ? 0 : std::strtod(i.c_str(), nullptr);
        } else {
            std::vector<double> o = gdcm::ImageHelper::GetOriginValue(f);
            std::vector<double> d = gdcm::ImageHelper::GetDirectionCosinesValue(f);
            std::vector<double> sp = gdcm::ImageHelper::GetSpacingValue(f);
            std::vector<double> ri = gdcm::ImageHelper::GetRescaleInterceptSlopeValue(f);
            h->have_position = o.size() >= 3;
            for (size_t k = 0; k < 3 && k < o.size(); k++)
                h->position[k] = o[k];
            h->have_orientation = d.size() >= 6;
            for (size_t k = 0; k < 6 && k < d.size(); k++)
                h->orientation[k] = d[k];
            /* GDCM's spacing is x (between columns), y (between rows), z. */
            h->pixel_spacing[0] = sp.size() > 1 ? sp[1] : 1;
            h->pixel_spacing[1] = sp.size() > 0 ? sp[0] : 1;
            h->frame_spacing = sp.size() > 2 ? sp[2] : 0;
            h->intercept = ri.size() > 0 ? ri[0] : 0;
            h->slope = ri.size() > 1 ? ri[1] : 1;
        }
        return 0;
    });
}

extern "C" int vv__dcm_frame_positions(const char *path, double *pos, int n, char *msg,
                                       size_t cap)
{
    return guarded(msg, cap, "the DICOM library failed to read it", [&]() -> int {
        gdcm::Reader r;
        if (!read_header(r, path)) {
            say(msg, cap, "not a DICOM file");
            return -1;
        }
        const gdcm::DataSet &ds = r.GetFile().GetDataSet();
        const gdcm::Tag per(0x5200, 0x9230), plane(0x0020, 0x9113), ipp(0x0020, 0x0032);
        if (!ds.FindDataElement(per))
            return 0;
        gdcm::SmartPointer<gdcm::SequenceOfItems> sq = ds.GetDataElement(per).GetValueAsSQ();
        if (!sq)
            return 0;
        int got = 0;
        for (gdcm::SequenceOfItems::SizeType i = 1; i <= sq->GetNumberOfItems() && got < n; i++) {
            const gdcm::DataSet &f = sq->GetItem(i).GetNestedDataSet();
            if (!f.FindDataElement(plane))
                break;
            gdcm::SmartPointer<gdcm::SequenceOfItems> pp = f.GetDataElement(plane).GetValueAsSQ();
            if (!pp || pp->GetNumberOfItems() < 1)
                break;
            const gdcm::DataSet &p = pp->GetItem(1).GetNestedDataSet();
            if (!p.FindDataElement(ipp))
                break;
            const gdcm::ByteValue *bv = p.GetDataElement(ipp).GetByteValue();
            if (!bv)
                break;
            std::string s(bv->GetPointer(), bv->GetLength());
            if (parse_doubles(s, pos + 3 * got, 3) != 3)
                break;
            got++;
        }
        return got;
    });
}

extern "C" int vv__dcm_read_pixels(const char *path, void *buf, size_t cap, char *msg,
                                   size_t msgcap)
{
    return guarded(msg, msgcap, "the DICOM library failed to decode it", [&]() -> int {
        gdcm::ImageReader r;
        r.SetFileName(path);
        if (!r.Read()) {
            say(msg, msgcap, "its pixel data cannot be read");
            return -1;
        }
        const gdcm::Image &img = r.GetImage();
        unsigned long n = img.GetBufferLength();
        if (n != cap) {
            char t[200];
            std::snprintf(t, sizeof t, "its pixel data decodes to %lu bytes, expected %zu", n, cap);
            say(msg, msgcap, t);
            return -1;
        }
        if (!img.GetBuffer(static_cast<char *>(buf))) {
            say(msg, msgcap, "its pixel data does not decode (transfer syntax not supported or "
                             "damaged)");
            return -1;
        }
        return 0;
    });
}
