// Image and depth-PNG I/O. Reference files are written with OpenCV directly, so channel order and
// bit depth are checked against an independent writer.
#include "trig/io/image.h"
#include "trig/io/resample.h"

#include <ATen/ATen.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "tests/support/shared_data.h"
#include "trig/core/error.h"

namespace trig::io {
namespace {

using test::ScratchDir;
using test::write_bytes;

using test::expect_error;

TEST(Image, ReadsBgrFilesAsRgb8And16Bit) {
  ScratchDir dir;
  // 2x3 image, pixel (0,0) pure blue in BGR order, (1,2) pure red, the rest a ramp.
  cv::Mat bgr(2, 3, CV_8UC3, cv::Scalar(10, 20, 30));
  bgr.at<cv::Vec3b>(0, 0) = cv::Vec3b(255, 0, 0);
  bgr.at<cv::Vec3b>(1, 2) = cv::Vec3b(0, 0, 255);
  const auto p8 = (dir / "c8.png").string();
  ASSERT_TRUE(cv::imwrite(p8, bgr));
  const at::Tensor t = read_image_rgb(p8);
  ASSERT_EQ(t.sizes(), (std::vector<int64_t>{3, 2, 3}));
  EXPECT_EQ(t.scalar_type(), at::kFloat);
  EXPECT_FLOAT_EQ(t[2][0][0].item<float>(), 1.f);  // blue
  EXPECT_FLOAT_EQ(t[0][0][0].item<float>(), 0.f);
  EXPECT_FLOAT_EQ(t[0][1][2].item<float>(), 1.f);  // red
  EXPECT_FLOAT_EQ(t[0][0][1].item<float>(), 30.f / 255.f);
  EXPECT_FLOAT_EQ(t[2][0][1].item<float>(), 10.f / 255.f);

  cv::Mat bgr16(1, 2, CV_16UC3, cv::Scalar(1000, 2000, 65535));
  const auto p16 = (dir / "c16.png").string();
  ASSERT_TRUE(cv::imwrite(p16, bgr16));
  const at::Tensor u = read_image_rgb(p16);
  EXPECT_FLOAT_EQ(u[0][0][1].item<float>(), 1.f);
  EXPECT_FLOAT_EQ(u[2][0][1].item<float>(), 1000.f / 65535.f);
  EXPECT_FLOAT_EQ(u[1][0][0].item<float>(), 2000.f / 65535.f);
}

TEST(Image, GreyIsReplicatedAndAlphaDropped) {
  ScratchDir dir;
  cv::Mat grey(2, 2, CV_8UC1, cv::Scalar(51));
  const auto pg = (dir / "g.png").string();
  ASSERT_TRUE(cv::imwrite(pg, grey));
  const at::Tensor g = read_image_rgb(pg);
  ASSERT_EQ(g.sizes(), (std::vector<int64_t>{3, 2, 2}));
  EXPECT_TRUE(at::allclose(g, at::full({3, 2, 2}, 0.2f)));
  cv::Mat bgra(1, 1, CV_8UC4, cv::Scalar(0, 255, 0, 7));
  const auto pa = (dir / "a.png").string();
  ASSERT_TRUE(cv::imwrite(pa, bgra));
  const at::Tensor a = read_image_rgb(pa);
  ASSERT_EQ(a.size(0), 3);
  EXPECT_FLOAT_EQ(a[1][0][0].item<float>(), 1.f);
}

TEST(Image, WriteRoundTrip) {
  ScratchDir dir;
  at::manual_seed(1);
  const at::Tensor u8 = at::randint(0, 256, {3, 5, 7}, at::kByte);
  const auto p = dir / "rt.png";
  write_image(p, u8);
  EXPECT_TRUE(at::equal(read_image_rgb(p), u8.to(at::kFloat) / 255.f));  // PNG is lossless
  // Float input: clamped, NaN -> 0, rounded to 8 bits.
  at::Tensor f = at::rand({3, 4, 4});
  f[0][0][0] = 2.f;
  f[1][0][0] = -1.f;
  f[2][0][0] = std::numeric_limits<float>::quiet_NaN();
  write_image(p, f);
  const at::Tensor back = read_image_rgb(p);
  const at::Tensor want = at::nan_to_num(f, 0.0).clamp(0, 1).mul(255).round().div(255);
  EXPECT_TRUE(at::allclose(back, want, 0, 1e-6));
  // Grey [H,W] is written as one channel.
  const auto pg = dir / "grey.png";
  write_image(pg, at::full({3, 2}, 0.6f));
  const cv::Mat m = cv::imread(pg.string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(m.channels(), 1);
  EXPECT_EQ(m.at<uint8_t>(0, 0), 153);
  // JPEG is lossy but close.
  const auto pj = dir / "smooth.jpg";
  const at::Tensor smooth = at::linspace(0, 1, 64).view({1, 1, 64}).expand({3, 16, 64}).contiguous();
  write_image(pj, smooth);
  EXPECT_LT((read_image_rgb(pj) - smooth).abs().max().item<float>(), 0.05f);
}

TEST(Image, DepthPngRoundTrip) {
  ScratchDir dir;
  const auto p = dir / "d.png";
  // Multiples of 1/256 m survive exactly; 0 stays 0; non-finite and negative -> 0; far is clamped.
  at::Tensor d = at::arange(12, at::kFloat).view({3, 4}) * (37.f / 256.f);
  d[0][1] = std::numeric_limits<float>::infinity();
  d[0][2] = std::numeric_limits<float>::quiet_NaN();
  d[0][3] = -5.f;
  d[1][0] = 1000.f;
  write_depth_png(p, d);
  const cv::Mat raw = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(raw.type(), CV_16UC1);
  EXPECT_EQ(raw.at<uint16_t>(2, 3), 11 * 37);
  EXPECT_EQ(raw.at<uint16_t>(1, 0), 65535);
  const at::Tensor back = read_depth_png(p);
  ASSERT_EQ(back.sizes(), (std::vector<int64_t>{3, 4}));
  EXPECT_EQ(back[0][0].item<float>(), 0.f);
  EXPECT_EQ(back[0][1].item<float>(), 0.f);
  EXPECT_EQ(back[0][2].item<float>(), 0.f);
  EXPECT_EQ(back[0][3].item<float>(), 0.f);
  EXPECT_EQ(back[1][0].item<float>(), 65535.f / 256.f);
  EXPECT_EQ(back[2][3].item<float>(), 11 * 37.f / 256.f);
  EXPECT_EQ(back[1][1].item<float>(), 5 * 37.f / 256.f);
  // Another scale.
  write_depth_png(p, at::full({1, 2}, 2.5f), 1000.f);
  EXPECT_EQ(read_depth_png(p, 1000.f)[0][1].item<float>(), 2.5f);
}

TEST(Image, BadFiles) {
  ScratchDir dir;
  const std::string missing = (dir / "missing.png").string();
  expect_error([&] { read_image_rgb(missing); }, missing, "not found");
  expect_error([&] { read_depth_png(missing); }, missing, "not found");
  const std::string garbage = (dir / "garbage.png").string();
  write_bytes(garbage, "\x89PNG\r\n\x1a\nthis is not really a png at all");
  expect_error([&] { read_image_rgb(garbage); }, garbage, "decode");
  expect_error([&] { read_depth_png(garbage); }, garbage, "decode");
  const std::string empty = (dir / "empty.jpg").string();
  write_bytes(empty, "");
  expect_error([&] { read_image_rgb(empty); }, empty, "empty");
  // 8-bit and 3-channel 16-bit PNGs are not depth maps; nor is a JPEG.
  const std::string d8 = (dir / "d8.png").string();
  ASSERT_TRUE(cv::imwrite(d8, cv::Mat(2, 2, CV_8UC1, cv::Scalar(9))));
  expect_error([&] { read_depth_png(d8); }, d8, "16-bit");
  const std::string d3 = (dir / "d3.png").string();
  ASSERT_TRUE(cv::imwrite(d3, cv::Mat(2, 2, CV_16UC3, cv::Scalar(9, 9, 9))));
  expect_error([&] { read_depth_png(d3); }, d3, "3 channel");
  const std::string jpg = (dir / "d.jpg").string();
  ASSERT_TRUE(cv::imwrite(jpg, cv::Mat(2, 2, CV_8UC1, cv::Scalar(9))));
  expect_error([&] { read_depth_png(jpg); }, jpg, "not a PNG");
}

// A fuzz finding: a PNG header declaring 2560x131074 RGBA pixels made the decoder allocate 1.3 GB.
// Both header kinds are checked before anything is decoded.
TEST(Image, HeadersBeyondThePixelLimitAreErrors) {
  ScratchDir dir;
  std::vector<uchar> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat(2, 2, CV_16UC1, cv::Scalar(9)), png));
  std::string big(png.begin(), png.end());
  const auto put32 = [&](size_t at, uint32_t v) {
    for (int i = 0; i < 4; ++i) big[at + i] = static_cast<char>(v >> (24 - 8 * i));
  };
  put32(16, 2560);
  put32(20, 131074);
  const std::string p = (dir / "big.png").string();
  write_bytes(p, big);
  expect_error([&] { read_depth_png(p); }, p, "2560x131074 pixels, more than");
  expect_error([&] { read_image_rgb(p); }, p, "more than");
  // Sides whose product does not fit int64 are caught side by side.
  put32(16, 0xFFFFFFFFu);
  put32(20, 0xFFFFFFFFu);
  write_bytes(p, big);
  expect_error([&] { read_depth_png(p); }, p, "4294967295x4294967295 pixels, more than");
  std::vector<uchar> jpg;
  ASSERT_TRUE(cv::imencode(".jpg", cv::Mat(16, 16, CV_8UC3, cv::Scalar(1, 2, 3)), jpg));
  std::string bigj(jpg.begin(), jpg.end());
  // The SOF0 marker's height and width fields.
  const size_t sof = bigj.find("\xFF\xC0");
  ASSERT_NE(sof, std::string::npos);
  bigj[sof + 5] = bigj[sof + 6] = bigj[sof + 7] = bigj[sof + 8] = '\xFF';
  const std::string pj = (dir / "big.jpg").string();
  write_bytes(pj, bigj);
  expect_error([&] { read_image_rgb(pj); }, pj, "65535x65535 pixels");
  expect_error([&] { read_image_rgb_resized(pj, 16, 16, 8, 8); }, pj, "more than");
  // The frame header after 128 KiB of APP segments (a large EXIF block) is still found: the check
  // walks the whole buffer (a reader that passed only its first 64 KiB let this header through).
  std::string padded = bigj.substr(0, 2);
  for (int k = 0; k < 2; ++k) {
    padded += std::string("\xFF\xE1\xFF\xFF", 4);  // APP1 of 65535 bytes (65533 of payload)
    padded += std::string(65533, '\0');
  }
  padded += bigj.substr(2);
  ASSERT_GT(padded.find("\xFF\xC0"), size_t{64 * 1024});
  expect_error([&] { check_image_header(padded, "exif.jpg"); }, "exif.jpg", "65535x65535 pixels");
}

// The reference for io::resample_bicubic_aa: at::_upsample_bicubic2d_aa of the widened image.
at::Tensor reference_resize(const at::Tensor& rgb_float, int64_t h, int64_t w) {
  return at::_upsample_bicubic2d_aa(rgb_float.unsqueeze(0), {h, w}, false, c10::nullopt, c10::nullopt).squeeze(0).clamp(0.0, 1.0);
}

TEST(Resample, EqualsUpsampleBicubicAaOfTheWidenedImage) {
  auto gen = at::make_generator<at::CPUGeneratorImpl>(3);
  const std::vector<std::pair<int64_t, int64_t>> sizes{{37, 70}, {200, 301}, {45, 320}, {90, 160}};
  for (const int channels : {1, 3, 4}) {
    for (const bool sixteen : {false, true}) {
      // 16-bit samples below 2^15, so that int16 storage holds the same bits as uint16.
      const double top = sixteen ? 65535.0 : 255.0;
      const auto hwc = at::randint(0, sixteen ? 32768 : 256, {90, 160, channels}, gen, at::kInt);
      const at::Tensor data = hwc.to(sixteen ? at::kShort : at::kByte).contiguous();
      // Planar RGB from the BGR(A) / grey pixels, widened.
      const at::Tensor rgb = (channels == 1 ? hwc.select(2, 0).unsqueeze(0).expand({3, 90, 160})
                                            : hwc.narrow(2, 0, 3).flip({2}).permute({2, 0, 1}))
                                 .to(at::kFloat)
                                 .div(top);
      PixelSource src;
      src.data = data.data_ptr();
      src.width = 160;
      src.height = 90;
      src.channels = channels;
      src.sixteen = sixteen;
      for (const auto& [h, w] : sizes) {
        EXPECT_LT((resample_bicubic_aa(src, h, w) - reference_resize(rgb, h, w)).abs().max().item<double>(), 4e-5)
            << channels << " channels, " << (sixteen ? 16 : 8) << "-bit, " << h << "x" << w;
      }
      if (channels == 3) {
        src.bgr = false;  // the same bytes read as RGB: the channels swap
        EXPECT_LT((resample_bicubic_aa(src, 37, 70).flip({0}) - reference_resize(rgb, 37, 70)).abs().max().item<double>(), 4e-5);
      }
    }
  }
  PixelSource empty;
  EXPECT_THROW(resample_bicubic_aa(empty, 4, 4), c10::Error);
}

TEST(Image, ResizedReadsMatchReadThenResize) {
  ScratchDir dir;
  // Smooth content with some edges, as camera images: a blurred random field plus a sharp box.
  auto gen = at::make_generator<at::CPUGeneratorImpl>(11);
  auto field = at::upsample_bilinear2d(at::rand({1, 3, 18, 32}, gen), {900, 1600}, false).squeeze(0);
  field.narrow(1, 300, 200).narrow(2, 500, 300).fill_(0.9);
  const auto png = dir / "frame.png", jpg = dir / "frame.jpg";
  write_image(png, field);
  write_image(jpg, field);
  // PNG: the same pixels, resized here and by ATen.
  const auto ref_png = reference_resize(read_image_rgb(png), 294, 518);
  EXPECT_LT((read_image_rgb_resized(png, 1600, 900, 518, 294) - ref_png).abs().max().item<double>(), 4e-5);
  // JPEG: at DCT scale 1/2 the pixels differ a little from the full decode (the readers' bound).
  EXPECT_EQ(jpeg_scale_denominator(1600, 900, 518, 294), 2);
  EXPECT_EQ(jpeg_scale_denominator(1600, 900, 400, 225), 4);
  EXPECT_EQ(jpeg_scale_denominator(960, 540, 518, 294), 1);
  EXPECT_EQ(jpeg_scale_denominator(8000, 4500, 100, 56), 8);
  const auto ref_jpg = reference_resize(read_image_rgb(jpg), 294, 518);
  const auto full = read_image_rgb_resized(jpg, 1600, 900, 518, 294, /*reduced_decode=*/false);
  EXPECT_LT((full - ref_jpg).abs().max().item<double>(), 4e-5);
  const auto diff = (read_image_rgb_resized(jpg, 1600, 900, 518, 294) - ref_jpg).abs().mul(255.0);
  EXPECT_LT(diff.mean().item<double>(), 1.0);
  EXPECT_LT(diff.max().item<double>(), 16.0);
  EXPECT_GT(diff.max().item<double>(), 0.0);  // it did decode at the reduced scale
  // A file of another size than declared: named, with both sizes (also when decoded reduced).
  expect_error([&] { read_image_rgb_resized(jpg, 1602, 900, 518, 294); }, jpg.string(), "image is 1600x900, expected 1602x900");
  expect_error([&] { read_image_rgb_resized(png, 1600, 901, 518, 294); }, png.string(), "expected 1600x901");
  expect_error([&] { decode_image_rgb_resized("garbage", "record 3", 16, 16, 8, 8); }, "record 3", "decode");
}

TEST(Image, BadTensorsAndPaths) {
  ScratchDir dir;
  const std::string p = (dir / "x.png").string();
  expect_error([&] { write_image(p, at::zeros({4, 2, 2})); }, p, "[3,H,W]");
  expect_error([&] { write_image(p, at::zeros({2, 2}, at::kInt)); }, p, "float");
  expect_error([&] { write_image(p, at::zeros({3, 0, 2})); }, p, "empty");
  const std::string noext = (dir / "noext").string();
  expect_error([&] { write_image(noext, at::zeros({2, 2})); }, noext, "extension");
  const std::string weird = (dir / "x.notaformat").string();
  expect_error([&] { write_image(weird, at::zeros({2, 2})); }, weird, "encode");
  expect_error([&] { write_depth_png(p, at::zeros({2, 2, 2})); }, p, "[H,W]");
  expect_error([&] { write_depth_png(p, at::zeros({2, 2}), 0.f); }, p, "scale");
  const std::string dj = (dir / "d.jpg").string();
  expect_error([&] { write_depth_png(dj, at::zeros({2, 2})); }, dj, ".png");
  EXPECT_FALSE(std::filesystem::exists(p));
}

}  // namespace
}  // namespace trig::io
